#!/usr/bin/env python3
"""The table of bench/localizer/accuracy_sweep.sh (standard library only).

stdin: lines "NAME DIR", DIR holding evaluate_TAG.json (`evaluate --json`), track_TAG.csv and
time_TAG.txt ("t_start t_end" of `localizer sequence`, seconds). argv[1]: TAG.
Figures after convergence are over the frames from the first converged update on (all of them,
whatever the filter says later); "never" converged scenes count 0 % there.
"""
import json
import sys


def percentile(values, p):
    """Linear interpolation between order statistics (numpy's default, as `evaluate`)."""
    if not values:
        return float("nan")
    v = sorted(values)
    pos = p / 100.0 * (len(v) - 1)
    i = int(pos)
    if i + 1 >= len(v):
        return v[-1]
    f = pos - i
    return v[i] * (1 - f) + v[i + 1] * f


def scene_row(name, directory, tag):
    with open(f"{directory}/evaluate_{tag}.json") as f:
        ev = json.load(f)
    frames = ev["per_frame"]
    first = next((i for i, fr in enumerate(frames) if fr["converged"] == 1), None)
    after = frames[first:] if first is not None else []
    wrong = ev["convergence"]["converged_to_wrong_place"] if ev["convergence"] else False

    def recall(frames_, t_m, a_deg):
        if not frames_:
            return 0.0
        ok = sum(1 for fr in frames_ if fr["position_error_m"] < t_m and
                 (fr["heading_error_deg"] is None or fr["heading_error_deg"] < a_deg))
        return 100.0 * ok / len(frames_)

    heads = [fr["heading_error_deg"] for fr in after if fr["heading_error_deg"] is not None]
    pos = [fr["position_error_m"] for fr in after]
    t0, t1 = (float(x) for x in open(f"{directory}/time_{tag}.txt").read().split())
    return {
        "name": name,
        "frames": len(frames),
        "conv": first + 1 if first is not None else -1,
        "wrong": wrong,
        "r1": recall(after, 0.25, 2.0),
        "r2": recall(after, 0.5, 5.0),
        "r3": recall(after, 5.0, 10.0),
        "r1_all": recall(frames, 0.25, 2.0),
        "hmed": percentile(heads, 50),
        "h95": percentile(heads, 95),
        "pmed": percentile(pos, 50) * 100.0,
        "ms": 1000.0 * (t1 - t0) / max(1, len(frames)),
    }


def main():
    tag = sys.argv[1] if len(sys.argv) > 1 else "run"
    rows = []
    for line in sys.stdin:
        parts = line.split()
        if len(parts) == 2:
            rows.append(scene_row(parts[0], parts[1], tag))
    header = ("scene", "conv", "wrong", "0.25m2d", "0.5m5d", "5m10d", "all.25/2", "hd_med",
              "hd_p95", "pos_med", "ms/fr")
    print("%-26s %5s %5s %8s %7s %7s %8s %7s %7s %8s %6s" % header)
    for r in rows:
        print("%-26s %5d %5s %7.1f%% %6.1f%% %6.1f%% %7.1f%% %7.2f %7.2f %6.1fcm %6.0f" % (
            r["name"], r["conv"], "YES" if r["wrong"] else "no", r["r1"], r["r2"], r["r3"],
            r["r1_all"], r["hmed"], r["h95"], r["pmed"], r["ms"]))
    if not rows:
        return
    conv = [r["conv"] for r in rows]
    print("worst over %d scenes: converge %s, wrong convergence %d, recall (0.25 m, 2 deg) after "
          "convergence min %.1f %% (%s), heading p95 max %.2f deg (%s), ms/frame max %.0f, "
          "mean %.0f" % (
              len(rows), "never in %d" % conv.count(-1) if -1 in conv else "max %d" % max(conv),
              sum(1 for r in rows if r["wrong"]), min(r["r1"] for r in rows),
              min(rows, key=lambda r: r["r1"])["name"], max(r["h95"] for r in rows),
              max(rows, key=lambda r: r["h95"])["name"], max(r["ms"] for r in rows),
              sum(r["ms"] for r in rows) / len(rows)))
    print("conv = 1-based update of the first converged belief (-1 never); recall columns after "
          "it (all.25/2: over all frames, as evaluate prints); hd_* = heading error after it, deg; "
          "pos_med = position error median after it; ms/fr = localizer sequence wall time / "
          "frames.")


if __name__ == "__main__":
    main()
