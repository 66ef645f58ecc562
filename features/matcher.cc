#include "features/matcher.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <opencv2/core/utility.hpp>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "base/checksum.h"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace helimap::features {
namespace {

// ------------------------------------------------------------------------------------------------
// Deterministic, platform-independent random numbers (SplitMix64, Steele et al. 2014). std::
// distributions are not used because their output differs between standard libraries.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, n), n > 0 (Lemire's multiply-shift; the tiny bias is irrelevant here).
  uint32_t Uniform(uint32_t n) {
    return static_cast<uint32_t>((static_cast<unsigned __int128>(Next()) * n) >> 64);
  }

 private:
  uint64_t state_;
};

// A separate stream per tree/table, so that tree t does not depend on how many numbers the
// construction of tree t-1 consumed.
Rng StreamRng(uint64_t seed, uint64_t stream) {
  Rng mix(seed ^ (0xD1B54A32D192ED03ull * (stream + 1)));
  return Rng(mix.Next());
}

// ------------------------------------------------------------------------------------------------
// Little-endian serialization with bounds-checked reading.
class ByteWriter {
 public:
  void U32(uint32_t v) {
    for (int i = 0; i < 4; ++i) bytes_.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  void U64(uint64_t v) {
    for (int i = 0; i < 8; ++i) bytes_.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  void I32(int32_t v) { U32(static_cast<uint32_t>(v)); }
  void F32(float v) {
    uint32_t u = 0;
    std::memcpy(&u, &v, 4);
    U32(u);
  }
  void Raw(const void* data, size_t size) {
    const uint8_t* p = static_cast<const uint8_t*>(data);
    bytes_.insert(bytes_.end(), p, p + size);
  }
  std::vector<uint8_t>& bytes() { return bytes_; }

 private:
  std::vector<uint8_t> bytes_;
};

class ByteReader {
 public:
  ByteReader(const uint8_t* data, size_t size) : data_(data), size_(size) {}
  bool U32(uint32_t* v) {
    if (size_ - pos_ < 4) return false;
    *v = 0;
    for (int i = 0; i < 4; ++i) *v |= static_cast<uint32_t>(data_[pos_ + i]) << (8 * i);
    pos_ += 4;
    return true;
  }
  bool U64(uint64_t* v) {
    if (size_ - pos_ < 8) return false;
    *v = 0;
    for (int i = 0; i < 8; ++i) *v |= static_cast<uint64_t>(data_[pos_ + i]) << (8 * i);
    pos_ += 8;
    return true;
  }
  bool I32(int32_t* v) {
    uint32_t u = 0;
    if (!U32(&u)) return false;
    *v = static_cast<int32_t>(u);
    return true;
  }
  bool F32(float* v) {
    uint32_t u = 0;
    if (!U32(&u)) return false;
    std::memcpy(v, &u, 4);
    return true;
  }
  size_t remaining() const { return size_ - pos_; }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
};

Status Truncated(const char* what) {
  return Status::Corruption(std::string("matcher index blob: truncated while reading ") + what);
}
Status Invalid(const std::string& what) {
  return Status::Corruption("matcher index blob: " + what);
}

// ------------------------------------------------------------------------------------------------
// Descriptor access and distances.

// A read-only view of the train (or query) descriptors.
struct DescriptorSet {
  cv::Mat mat;  // rows x cols, CV_32F or CV_8U.
  DescriptorType type = DescriptorType::kFloat32;
  int rows() const { return mat.rows; }
  int cols() const { return mat.cols; }
  const uint8_t* Row(int i) const { return mat.ptr<uint8_t>(i); }
};

// Squared L2 of float rows in eight independent partial sums in a fixed order: lane k sums the
// dimensions i = k (mod 8) of the first floor(cols / 8) * 8, the lanes are combined as
// ((l0 + l1) + (l2 + l3)) + ((l4 + l5) + (l6 + l7)) and the remaining dimensions added in order.
// IEEE-exact and identical on every machine (no -ffast-math reassociation, no fused multiply-add);
// with SSE2 the eight lanes are two vectors of four, the same operations on the same values.
struct Lanes8 {
#if defined(__SSE2__)
  __m128 lo = _mm_setzero_ps();
  __m128 hi = _mm_setzero_ps();
  void Add8(const float* x, const float* y) {
    const __m128 d0 = _mm_sub_ps(_mm_loadu_ps(x), _mm_loadu_ps(y));
    const __m128 d1 = _mm_sub_ps(_mm_loadu_ps(x + 4), _mm_loadu_ps(y + 4));
    lo = _mm_add_ps(lo, _mm_mul_ps(d0, d0));
    hi = _mm_add_ps(hi, _mm_mul_ps(d1, d1));
  }
  float Combine() const {
    // [l0 + l1, l2 + l3, l4 + l5, l6 + l7].
    const __m128 even = _mm_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0));
    const __m128 odd = _mm_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1));
    float pair[4];
    _mm_storeu_ps(pair, _mm_add_ps(even, odd));
    return (pair[0] + pair[1]) + (pair[2] + pair[3]);
  }
#else
  float lane[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  void Add8(const float* x, const float* y) {
    for (int k = 0; k < 8; ++k) {
      const float d = x[k] - y[k];
      lane[k] += d * d;
    }
  }
  float Combine() const {
    return ((lane[0] + lane[1]) + (lane[2] + lane[3])) +
           ((lane[4] + lane[5]) + (lane[6] + lane[7]));
  }
#endif
};

// The end of both L2 sums from dimension `i` on: the remaining blocks of 8 into the lanes, the
// lanes combined, then the last cols % 8 terms in order.
float FinishL2(Lanes8* lanes, const float* x, const float* y, int i, int cols) {
  for (; i + 8 <= cols; i += 8) lanes->Add8(x + i, y + i);
  float sum = lanes->Combine();
  for (; i < cols; ++i) {
    const float d = x[i] - y[i];
    sum += d * d;
  }
  return sum;
}

float L2SquaredFloat(const uint8_t* a, const uint8_t* b, int cols) {
  Lanes8 lanes;
  return FinishL2(&lanes, reinterpret_cast<const float*>(a), reinterpret_cast<const float*>(b), 0,
                  cols);
}

// L2SquaredFloat() with early abandoning (as FLANN's distance functors): every 16 dimensions the
// lanes summed so far are combined as at the end; once that partial sum exceeds `bound` the
// result can only be larger (every term is >= 0 and rounding is monotone), so it is returned as
// is, a value > bound that the caller rejects. A distance that is completed is bit-identical to
// L2SquaredFloat()'s.
float L2SquaredFloatBounded(const float* x, const float* y, int cols, float bound) {
  Lanes8 lanes;
  int i = 0;
  for (; i + 16 <= cols; i += 16) {
    lanes.Add8(x + i, y + i);
    lanes.Add8(x + i + 8, y + i + 8);
    if (i + 16 < cols) {
      const float partial = lanes.Combine();
      if (partial > bound) return partial;
    }
  }
  return FinishL2(&lanes, x, y, i, cols);
}

float L2SquaredUint8(const uint8_t* a, const uint8_t* b, int cols) {
  int64_t sum = 0;
  for (int i = 0; i < cols; ++i) {
    const int d = static_cast<int>(a[i]) - static_cast<int>(b[i]);
    sum += d * d;
  }
  return static_cast<float>(sum);
}

// Sum of (a[i] - b[i])^2 over 16 bytes, in four exact int32 lanes.
#if defined(__SSE2__)
inline __m128i SquaredDiff16(const uint8_t* a, const uint8_t* b) {
  const __m128i zero = _mm_setzero_si128();
  const __m128i x = _mm_loadu_si128(reinterpret_cast<const __m128i*>(a));
  const __m128i y = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b));
  const __m128i dlo = _mm_sub_epi16(_mm_unpacklo_epi8(x, zero), _mm_unpacklo_epi8(y, zero));
  const __m128i dhi = _mm_sub_epi16(_mm_unpackhi_epi8(x, zero), _mm_unpackhi_epi8(y, zero));
  return _mm_add_epi32(_mm_madd_epi16(dlo, dlo), _mm_madd_epi16(dhi, dhi));
}
inline int64_t HorizontalSum(__m128i v) {
  int32_t lane[4];
  _mm_storeu_si128(reinterpret_cast<__m128i*>(lane), v);
  return static_cast<int64_t>(lane[0]) + lane[1] + lane[2] + lane[3];
}
#endif

// L2SquaredUint8() with early abandoning every 16 dimensions (exact integers: any partial sum
// whose float exceeds `bound` proves the final one does).
float L2SquaredUint8Bounded(const uint8_t* a, const uint8_t* b, int cols, float bound) {
  int64_t sum = 0;
  int i = 0;
  for (; i + 16 <= cols; i += 16) {
#if defined(__SSE2__)
    sum += HorizontalSum(SquaredDiff16(a + i, b + i));
#else
    int32_t block = 0;
    for (int k = 0; k < 16; ++k) {
      const int d = static_cast<int>(a[i + k]) - static_cast<int>(b[i + k]);
      block += d * d;
    }
    sum += block;
#endif
    if (i + 16 < cols && static_cast<float>(sum) > bound) return static_cast<float>(sum);
  }
  for (; i < cols; ++i) {
    const int d = static_cast<int>(a[i]) - static_cast<int>(b[i]);
    sum += d * d;
  }
  return static_cast<float>(sum);
}

float Hamming(const uint8_t* a, const uint8_t* b, int cols) {
  int bits = 0;
  int i = 0;
  for (; i + 8 <= cols; i += 8) {
    uint64_t x = 0;
    uint64_t y = 0;
    std::memcpy(&x, a + i, 8);
    std::memcpy(&y, b + i, 8);
    bits += __builtin_popcountll(x ^ y);
  }
  for (; i < cols; ++i) bits += __builtin_popcount(static_cast<unsigned>(a[i] ^ b[i]));
  return static_cast<float>(bits);
}

// The search distance: squared L2 for float32/uint8 (monotone in L2, cheaper), bits for binary.
// ToReported() converts it to the distance the API reports.
struct Metric {
  DescriptorType type;
  int cols;
  float operator()(const uint8_t* a, const uint8_t* b) const {
    switch (type) {
      case DescriptorType::kFloat32:
        return L2SquaredFloat(a, b, cols);
      case DescriptorType::kUint8:
        return L2SquaredUint8(a, b, cols);
      case DescriptorType::kBinary:
        return Hamming(a, b, cols);
    }
    return 0.0f;
  }
  float ToReported(float d) const { return type == DescriptorType::kBinary ? d : std::sqrt(d); }
  // Element `dim` of a row as a float (kd-tree only; not for binary).
  float Element(const uint8_t* row, int dim) const {
    if (type == DescriptorType::kFloat32) return reinterpret_cast<const float*>(row)[dim];
    return static_cast<float>(row[dim]);
  }
};

// The k best (distance, index) pairs seen so far, ordered by distance then index so that results
// do not depend on the order in which candidates were visited.
class KnnResult {
 public:
  explicit KnnResult(int k) { Reset(k); }
  // Empties the set for a new query, keeping the allocation.
  void Reset(int k) {
    k_ = static_cast<size_t>(k);
    items_.clear();
    items_.reserve(k_ + 1);
  }
  bool full() const { return items_.size() >= k_; }
  float worst() const {
    return full() ? items_.back().first : std::numeric_limits<float>::infinity();
  }
  void Add(float distance, int index) {
    const std::pair<float, int> item(distance, index);
    if (full() && !(item < items_.back())) return;
    items_.insert(std::upper_bound(items_.begin(), items_.end(), item), item);
    if (items_.size() > k_) items_.pop_back();
  }
  const std::vector<std::pair<float, int>>& items() const { return items_; }

 private:
  size_t k_ = 1;
  std::vector<std::pair<float, int>> items_;
};

// A pending branch of a best-bin-first search: (priority, tree, node).
struct Branch {
  float distance;
  int tree;
  int node;
  bool operator>(const Branch& o) const {
    if (distance != o.distance) return distance > o.distance;
    if (tree != o.tree) return tree > o.tree;
    return node > o.node;
  }
};

// A pending kd-tree branch, ordered as the documented search orders them: by distance, then tree,
// then the node's id in the serialized tree. `key` packs that order into one integer (the bits of
// a non-negative float grow with its value): distance bits << 32 | tree << 26 | node >> shift,
// `node` settles what the shifted-out bits leave equal (shift = 0 unless a tree has more than
// 2^26 nodes). `ref` is the node in the compact in-memory tree (KdTreeIndex::Packed: >= 0 an
// internal node, < 0 the leaf of row ~ref).
struct KdBranch {
  uint64_t key;
  int32_t node;
  int32_t ref;
  float distance() const {
    const uint32_t bits = static_cast<uint32_t>(key >> 32);
    float d = 0.0f;
    std::memcpy(&d, &bits, 4);
    return d;
  }
  int32_t tree() const { return static_cast<int32_t>((key >> 26) & 63u); }
  bool operator<(const KdBranch& o) const { return key < o.key || (key == o.key && node < o.node); }
  bool operator>(const KdBranch& o) const { return o < *this; }
};

// A binary min-heap over a caller-owned vector (std::push_heap / pop_heap), so that a thread's
// searches reuse one allocation. `T` must be totally ordered by operator>: the pop order is then
// that of any correct priority queue.
template <typename T>
class MinHeap {
 public:
  explicit MinHeap(std::vector<T>* storage) : v_(storage) { v_->clear(); }
  bool empty() const { return v_->empty(); }
  const T& top() const { return v_->front(); }
  void push(const T& item) {
    v_->push_back(item);
    std::push_heap(v_->begin(), v_->end(), std::greater<T>());
  }
  T pop() {
    std::pop_heap(v_->begin(), v_->end(), std::greater<T>());
    const T item = v_->back();
    v_->pop_back();
    return item;
  }

 private:
  std::vector<T>* v_;
};

// A radix heap (Ahuja, Mehlhorn, Orlin & Tarjan, JACM 1990) of KdBranch: O(1) pushes, pops in
// key order (ties of `key` by node). It needs every pushed key >= the last popped one, which
// best-bin-first guarantees: the root descents push before the first pop, and a descent from a
// popped branch (d, tree t, node n) only queues branches (d' >= d, t, n' > n) of the same tree.
// (Keys below the last popped one would wait in `under_` and be popped first, so the heap stays
// exact for any push order; the kd-tree search never takes that path.)
class RadixHeap {
 public:
  bool empty() const { return mask_ == 0 && under_.empty(); }
  void clear() {
    while (mask_ != 0) {
      const int b = __builtin_ctzll(mask_);
      buckets_[b].clear();
      mask_ &= mask_ - 1;
    }
    top_.clear();
    under_.clear();
    last_ = 0;
  }
  void push(const KdBranch& x) {
    if (x.key < last_) {
      under_.push_back(x);
      return;
    }
    Put(x);
  }
  KdBranch pop() {
    if (!under_.empty()) {
      size_t best = 0;
      for (size_t i = 1; i < under_.size(); ++i) best = under_[i] < under_[best] ? i : best;
      const KdBranch x = under_[best];
      under_[best] = under_.back();
      under_.pop_back();
      return x;
    }
    if (top_.empty()) {
      const int b = __builtin_ctzll(mask_);
      std::vector<KdBranch>& bucket = buckets_[b];
      uint64_t min_key = bucket[0].key;
      for (const KdBranch& x : bucket) min_key = std::min(min_key, x.key);
      last_ = min_key;
      mask_ &= ~(uint64_t{1} << b);
      for (const KdBranch& x : bucket) Put(x);
      bucket.clear();
    }
    // top_ holds the branches whose key equals last_: the smallest node first.
    size_t best = 0;
    for (size_t i = 1; i < top_.size(); ++i) best = top_[i].node < top_[best].node ? i : best;
    const KdBranch x = top_[best];
    top_[best] = top_.back();
    top_.pop_back();
    return x;
  }

 private:
  void Put(const KdBranch& x) {
    if (x.key == last_) {
      top_.push_back(x);
      return;
    }
    const int b = 63 - __builtin_clzll(x.key ^ last_);
    buckets_[b].push_back(x);
    mask_ |= uint64_t{1} << b;
  }
  std::vector<KdBranch>
      buckets_[64];              // Bucket b: keys whose highest bit differing from last_ is b.
  uint64_t mask_ = 0;            // Non-empty buckets.
  std::vector<KdBranch> top_;    // Keys equal to last_.
  std::vector<KdBranch> under_;  // Keys below last_ (equal distance, smaller tree/node).
  uint64_t last_ = 0;
};

// Per-thread scratch, reused across queries: which train rows were already compared for the
// current query (a bitset, small enough to stay in the L1/L2 cache; the words set by a query are
// listed and cleared by the next Reset()), the branch heaps and the k-NN set.
struct Scratch {
  std::vector<uint64_t> visited;
  std::vector<uint32_t> touched;  // Words of `visited` that are not zero.
  std::vector<Branch> branches;
  RadixHeap kd_branches;
  KnnResult result{1};
  std::vector<Scratch> slots;  // One per query searched at the same time (SearchRows()).
  void Reset(int rows) {
    const size_t words = (static_cast<size_t>(rows) + 63) / 64;
    if (visited.size() != words) {
      visited.assign(words, 0);
    } else {
      for (uint32_t w : touched) visited[w] = 0;
    }
    touched.clear();
  }
  // True the first time `i` is seen for the current query.
  bool Visit(int i) {
    const uint32_t w = static_cast<uint32_t>(i) >> 6;
    const uint64_t bit = uint64_t{1} << (static_cast<uint32_t>(i) & 63);
    uint64_t& word = visited[w];
    if (word & bit) return false;
    if (word == 0) touched.push_back(w);
    word |= bit;
    return true;
  }
};

// ------------------------------------------------------------------------------------------------
// Index interface.
class NnIndex {
 public:
  virtual ~NnIndex() = default;
  // Searches the k nearest neighbours of `query`, comparing about `checks` descriptors.
  virtual void Search(const DescriptorSet& data, const Metric& metric, const uint8_t* query,
                      int checks, Scratch* scratch, KnnResult* result) const = 0;
  // Searches the k nearest neighbours of query rows [begin, end), appended to out[q] as reported
  // distances. The default calls Search() row by row; an index may interleave rows, with the same
  // result for every row.
  virtual void SearchRows(const DescriptorSet& data, const Metric& metric, const cv::Mat& queries,
                          int begin, int end, int checks, int k, Scratch* scratch,
                          std::vector<std::vector<Neighbor>>* out) const {
    for (int q = begin; q < end; ++q) {
      scratch->Reset(data.rows());
      KnnResult& result = scratch->result;
      result.Reset(k);
      Search(data, metric, queries.ptr<uint8_t>(q), checks, scratch, &result);
      AppendNeighbors(metric, result, &(*out)[static_cast<size_t>(q)]);
    }
  }
  // Appends the structure (algorithm-specific payload) to `out`.
  virtual void Serialize(ByteWriter* out) const = 0;

 protected:
  static void AppendNeighbors(const Metric& metric, const KnnResult& result,
                              std::vector<Neighbor>* neighbors) {
    neighbors->reserve(neighbors->size() + result.items().size());
    for (const auto& [distance, row] : result.items()) {
      neighbors->push_back(Neighbor{row, metric.ToReported(distance)});
    }
  }
};

class BruteForceIndex final : public NnIndex {
 public:
  void Search(const DescriptorSet& data, const Metric& metric, const uint8_t* query, int checks,
              Scratch* scratch, KnnResult* result) const override {
    for (int i = 0; i < data.rows(); ++i) result->Add(metric(query, data.Row(i)), i);
  }
  void Serialize(ByteWriter* out) const override {}
};

// Validates that `ids` is a list of `n` row indices each in [0, rows).
bool ValidIds(const std::vector<int32_t>& ids, int rows) {
  for (int32_t id : ids) {
    if (id < 0 || id >= rows) return false;
  }
  return true;
}

bool ReadIds(ByteReader* in, size_t count, std::vector<int32_t>* ids) {
  if (in->remaining() / 4 < count) return false;
  ids->resize(count);
  for (size_t i = 0; i < count; ++i) in->I32(&(*ids)[i]);
  return true;
}

// ------------------------------------------------------------------------------------------------
// Randomized kd-tree forest (FLANN's KDTreeIndex).
//
// The serialized trees (`Tree::nodes`, docs/features.md) hold leaves as nodes of their own. The
// search runs on a compact copy (`Tree::packed`): internal nodes only, in the same (preorder)
// order, 16 bytes each, the leaves' rows stored in their parents, so that a descent touches half
// the memory and no leaf node. Node ids of the serialized tree are recomputed on the way down
// (preorder: child a = id + 1, child b = id + 2 * leaves under a), so that pending branches are
// ordered exactly as the documented search orders them.
class KdTreeIndex final : public NnIndex {
 public:
  // A node: internal (dim >= 0) with children `a` < `b` ids greater than its own, or a leaf
  // (dim == -1) holding row `a`.
  struct Node {
    int32_t dim = -1;
    float cut = 0.0f;
    int32_t a = 0;
    int32_t b = 0;
  };
  // An internal node of the compact tree. Child a is the next packed node (when internal) or the
  // leaf of row ~a (a < 0); for an internal child a, `a` holds the number of leaves under it.
  // `b` is the packed index of child b (>= 0) or ~row of its leaf.
  struct Packed {
    float cut;
    int32_t dim;
    int32_t a;
    int32_t b;
  };
  struct Tree {
    std::vector<Node> nodes;  // nodes[0] is the root (when the set is not empty).
    std::vector<Packed> packed;
    int32_t root_ref = 0;  // 0 (packed[0]) or ~row when the root is a leaf.
  };

  static std::unique_ptr<KdTreeIndex> Build(const DescriptorSet& data, const Metric& metric,
                                            int num_trees, uint64_t seed) {
    auto index = std::make_unique<KdTreeIndex>();
    index->trees_.resize(static_cast<size_t>(num_trees));
    // The build reads one dimension of many random rows at every split: a column-major copy keeps
    // those reads within one column (rows * 4 bytes) instead of one cache line per row.
    const int rows = data.rows();
    const int cols = data.cols();
    std::vector<float> columns(static_cast<size_t>(rows) * static_cast<size_t>(cols));
    for (int r = 0; r < rows; ++r) {
      const uint8_t* row = data.Row(r);
      for (int d = 0; d < cols; ++d) {
        columns[static_cast<size_t>(d) * static_cast<size_t>(rows) + static_cast<size_t>(r)] =
            metric.Element(row, d);
      }
    }
    for (int t = 0; t < num_trees; ++t) {
      Rng rng = StreamRng(seed, static_cast<uint64_t>(t));
      std::vector<int> ind(static_cast<size_t>(rows));
      std::iota(ind.begin(), ind.end(), 0);
      // Randomize the order so that the mean is estimated on an unbiased sample (FLANN).
      for (size_t i = ind.size(); i > 1; --i) {
        std::swap(ind[i - 1], ind[rng.Uniform(static_cast<uint32_t>(i))]);
      }
      Tree& tree = index->trees_[static_cast<size_t>(t)];
      tree.nodes.reserve(rows == 0 ? 0 : 2 * static_cast<size_t>(rows) - 1);
      if (!ind.empty()) {
        index->Divide(data, metric, columns.data(), ind.data(), static_cast<int>(ind.size()), &rng,
                      &tree);
      }
      Pack(&tree);
    }
    index->SetNodeShift();
    return index;
  }

  static Expected<std::unique_ptr<KdTreeIndex>> Load(ByteReader* in, const DescriptorSet& data) {
    auto index = std::make_unique<KdTreeIndex>();
    uint32_t num_trees = 0;
    if (!in->U32(&num_trees)) return Truncated("kd-tree count");
    if (num_trees < 1 || num_trees > 64) return Invalid("kd-tree count out of range");
    const size_t max_nodes = data.rows() == 0 ? 0 : 2 * static_cast<size_t>(data.rows()) - 1;
    index->trees_.resize(num_trees);
    for (Tree& tree : index->trees_) {
      uint32_t num_nodes = 0;
      if (!in->U32(&num_nodes)) return Truncated("kd-tree node count");
      if (num_nodes != max_nodes) return Invalid("kd-tree node count does not match the rows");
      if (in->remaining() / 16 < num_nodes) return Truncated("kd-tree nodes");
      tree.nodes.resize(num_nodes);
      for (uint32_t i = 0; i < num_nodes; ++i) {
        Node& node = tree.nodes[i];
        in->I32(&node.dim);
        in->F32(&node.cut);
        in->I32(&node.a);
        in->I32(&node.b);
        if (node.dim == -1) {
          if (node.a < 0 || node.a >= data.rows()) return Invalid("kd-tree leaf row out of range");
        } else {
          if (node.dim < 0 || node.dim >= data.cols()) {
            return Invalid("kd-tree split dimension out of range");
          }
          if (!std::isfinite(node.cut)) return Invalid("kd-tree split value not finite");
          // Children strictly after the parent: the structure is acyclic and every walk ends.
          if (node.a <= static_cast<int32_t>(i) || node.b <= node.a ||
              node.b >= static_cast<int32_t>(num_nodes)) {
            return Invalid("kd-tree child index out of range");
          }
        }
      }
      // Preorder, as documented and as Build() writes: every subtree occupies the ids
      // [id, id + size), child a = id + 1, child b = a + size(a).
      std::vector<int32_t> size(num_nodes, 1);
      for (uint32_t j = num_nodes; j-- > 0;) {
        const Node& node = tree.nodes[j];
        if (node.dim == -1) continue;
        if (node.a != static_cast<int32_t>(j) + 1 ||
            node.b != node.a + size[static_cast<size_t>(node.a)]) {
          return Invalid("kd-tree nodes are not in preorder");
        }
        size[j] = 1 + size[static_cast<size_t>(node.a)] + size[static_cast<size_t>(node.b)];
      }
      if (num_nodes > 0 && size[0] != static_cast<int32_t>(num_nodes)) {
        return Invalid("kd-tree nodes are not one tree in preorder");
      }
      Pack(&tree);
    }
    index->SetNodeShift();
    return index;
  }

  void Serialize(ByteWriter* out) const override {
    out->U32(static_cast<uint32_t>(trees_.size()));
    for (const Tree& tree : trees_) {
      out->U32(static_cast<uint32_t>(tree.nodes.size()));
      for (const Node& n : tree.nodes) {
        out->I32(n.dim);
        out->F32(n.cut);
        out->I32(n.a);
        out->I32(n.b);
      }
    }
  }

  void Search(const DescriptorSet& data, const Metric& metric, const uint8_t* query, int checks,
              Scratch* scratch, KnnResult* result) const override {
    if (data.rows() == 0) return;
    Probe probe;
    probe.query = query;
    probe.result = result;
    probe.scratch = scratch;
    probe.heap = &scratch->kd_branches;
    probe.Start();
    if (data.type == DescriptorType::kFloat32) {
      while (Step<float>(data, checks, &probe)) {
      }
    } else {
      while (Step<uint8_t>(data, checks, &probe)) {
      }
    }
  }

  // Searches kInterleave query rows at a time, one memory-dependent step of each in turn (a node
  // or a row, prefetched the step before), so that their cache misses overlap instead of
  // following each other. Every row's sequence of steps is that of Search(): same result.
  void SearchRows(const DescriptorSet& data, const Metric& metric, const cv::Mat& queries,
                  int begin, int end, int checks, int k, Scratch* scratch,
                  std::vector<std::vector<Neighbor>>* out) const override {
    if (data.type == DescriptorType::kFloat32) {
      SearchRowsT<float>(data, metric, queries, begin, end, checks, k, scratch, out);
    } else {
      SearchRowsT<uint8_t>(data, metric, queries, begin, end, checks, k, scratch, out);
    }
  }

 private:
  static constexpr int kInterleave = 8;

  // The state of one query's best-bin-first search, advanced by Step().
  struct Probe {
    enum class Mode { kNext, kNode, kCompare };
    const uint8_t* query = nullptr;
    KnnResult* result = nullptr;
    Scratch* scratch = nullptr;  // Visited rows.
    RadixHeap* heap = nullptr;
    int checked = 0;
    int next_tree = 0;  // Trees not yet descended from the root.
    Mode mode = Mode::kNext;
    // The current descent: tree, packed reference, serialized id, branch distance; the row to
    // compare in kCompare.
    int32_t tree = 0;
    int32_t ref = 0;
    int32_t id = 0;
    float min_distance = 0.0f;
    void Start() {
      heap->clear();
      checked = 0;
      next_tree = 0;
      mode = Mode::kNext;
    }
  };

  // Squared L2 of a query and a train row, abandoned once above `bound` (see
  // L2SquaredFloatBounded()).
  static float Distance(const float* query, const uint8_t* row, int cols, float bound) {
    return L2SquaredFloatBounded(query, reinterpret_cast<const float*>(row), cols, bound);
  }
  static float Distance(const uint8_t* query, const uint8_t* row, int cols, float bound) {
    return L2SquaredUint8Bounded(query, row, cols, bound);
  }

  static void PrefetchRow(const DescriptorSet& data, int row) {
    const uint8_t* p = data.Row(row);
    const size_t bytes = static_cast<size_t>(data.cols()) * data.mat.elemSize();
    for (size_t off = 0; off < bytes; off += 64) __builtin_prefetch(p + off);
  }

  // Advances `p` by one step and returns true, or returns false when its search has ended. The
  // steps are those of the documented search (docs/features.md): descend every tree from the
  // root, then, while fewer than `checks` rows were compared or fewer than k found, the pending
  // branch of smallest (distance, tree, node); a descent stops when its branch is farther than
  // the k-th neighbour, queues the far side of every split with FLANN's incremental
  // (approximate) distance to that half-space, and compares its leaf's row (once per query).
  template <typename T>
  bool Step(const DescriptorSet& data, int checks, Probe* p) const {
    const T* query = reinterpret_cast<const T*>(p->query);
    KnnResult* result = p->result;
    for (;;) {
      switch (p->mode) {
        case Probe::Mode::kCompare: {
          const int row = ~p->ref;
          result->Add(Distance(query, data.Row(row), data.cols(), result->worst()), row);
          p->mode = Probe::Mode::kNext;
          break;
        }
        case Probe::Mode::kNext: {
          if (p->next_tree < static_cast<int>(trees_.size())) {
            p->tree = p->next_tree++;
            p->ref = trees_[static_cast<size_t>(p->tree)].root_ref;
            p->id = 0;
            p->min_distance = 0.0f;
          } else if (!p->heap->empty() && (p->checked < checks || !result->full())) {
            const KdBranch b = p->heap->pop();
            p->tree = b.tree();
            p->ref = b.ref;
            p->id = b.node;
            p->min_distance = b.distance();
          } else {
            return false;
          }
          if (p->min_distance > result->worst()) break;  // Stays kNext.
          if (p->ref >= 0) {
            __builtin_prefetch(&trees_[static_cast<size_t>(p->tree)].packed[p->ref]);
            p->mode = Probe::Mode::kNode;
            return true;
          }
          if (EnterLeaf(data, checks, p)) return true;
          break;
        }
        case Probe::Mode::kNode: {
          const Packed* nodes = trees_[static_cast<size_t>(p->tree)].packed.data();
          RadixHeap& heap = *p->heap;
          const uint64_t tree_bits = static_cast<uint64_t>(p->tree) << 26;
          for (;;) {
            const Packed& node = nodes[p->ref];
            const float diff = static_cast<float>(query[node.dim]) - node.cut;
            const int32_t a_ref = node.a < 0 ? node.a : p->ref + 1;
            const int32_t a_id = p->id + 1;
            const int32_t b_id = p->id + 2 * (node.a < 0 ? 1 : node.a);
            const bool near_a = diff < 0;
            const int32_t other_ref = near_a ? node.b : a_ref;
            const int32_t other_id = near_a ? b_id : a_id;
            const int32_t next_ref = near_a ? a_ref : node.b;
            p->id = near_a ? a_id : b_id;
            const float other_distance = p->min_distance + diff * diff;
            if (other_distance < result->worst()) {
              uint32_t bits = 0;
              std::memcpy(&bits, &other_distance, 4);
              heap.push(KdBranch{(static_cast<uint64_t>(bits) << 32) | tree_bits |
                                     (static_cast<uint32_t>(other_id) >> node_shift_),
                                 other_id, other_ref});
            }
            const int32_t here = p->ref;
            p->ref = next_ref;
            if (next_ref < 0) break;
            // The adjacent node is most likely in the cache line just read: no switch.
            if (next_ref == here + 1) continue;
            __builtin_prefetch(&nodes[next_ref]);
            return true;
          }
          if (EnterLeaf(data, checks, p)) return true;
          p->mode = Probe::Mode::kNext;
          break;
        }
      }
    }
  }

  // At the leaf ~p->ref: true (and kCompare, its row prefetched) when the row is to be compared.
  static bool EnterLeaf(const DescriptorSet& data, int checks, Probe* p) {
    p->mode = Probe::Mode::kNext;
    if (p->checked >= checks && p->result->full()) return false;
    const int row = ~p->ref;
    if (!p->scratch->Visit(row)) return false;
    ++p->checked;
    PrefetchRow(data, row);
    p->mode = Probe::Mode::kCompare;
    return true;
  }

  template <typename T>
  void SearchRowsT(const DescriptorSet& data, const Metric& metric, const cv::Mat& queries,
                   int begin, int end, int checks, int k, Scratch* scratch,
                   std::vector<std::vector<Neighbor>>* out) const {
    if (data.rows() == 0 || begin >= end) return;
    // One visited set, heap and k-NN set per slot.
    if (scratch->slots.size() < static_cast<size_t>(kInterleave)) {
      scratch->slots.resize(static_cast<size_t>(kInterleave));
    }
    Probe probes[kInterleave];
    int query_of[kInterleave];
    int active = 0;
    int next = begin;
    const auto load = [&](int slot) {
      Scratch& s = scratch->slots[static_cast<size_t>(slot)];
      s.Reset(data.rows());
      s.result.Reset(k);
      Probe& p = probes[slot];
      p.query = queries.ptr<uint8_t>(next);
      p.result = &s.result;
      p.scratch = &s;
      p.heap = &s.kd_branches;
      p.Start();
      query_of[slot] = next++;
    };
    for (; active < kInterleave && next < end; ++active) load(active);
    while (active > 0) {
      for (int slot = 0; slot < active;) {
        if (Step<T>(data, checks, &probes[slot])) {
          ++slot;
          continue;
        }
        AppendNeighbors(metric, *probes[slot].result, &(*out)[static_cast<size_t>(query_of[slot])]);
        if (next < end) {
          load(slot);
          ++slot;
        } else {
          // Move the last active slot here; its scratch moves with it.
          --active;
          if (slot != active) {
            std::swap(scratch->slots[static_cast<size_t>(slot)],
                      scratch->slots[static_cast<size_t>(active)]);
            probes[slot] = probes[active];
            query_of[slot] = query_of[active];
            Scratch& s = scratch->slots[static_cast<size_t>(slot)];
            probes[slot].result = &s.result;
            probes[slot].scratch = &s;
            probes[slot].heap = &s.kd_branches;
          }
        }
      }
    }
  }

  // Builds `packed` from `nodes` (which must be one tree in preorder).
  static void Pack(Tree* tree) {
    const std::vector<Node>& nodes = tree->nodes;
    tree->packed.clear();
    if (nodes.empty()) return;
    if (nodes[0].dim == -1) {
      tree->root_ref = ~nodes[0].a;
      return;
    }
    const size_t n = nodes.size();
    std::vector<int32_t> leaves(n, 1);
    std::vector<int32_t> packed_id(n, -1);
    int32_t next = 0;
    for (size_t i = 0; i < n; ++i) {
      if (nodes[i].dim != -1) packed_id[i] = next++;
    }
    for (size_t i = n; i-- > 0;) {
      if (nodes[i].dim != -1) {
        leaves[i] =
            leaves[static_cast<size_t>(nodes[i].a)] + leaves[static_cast<size_t>(nodes[i].b)];
      }
    }
    tree->packed.resize(static_cast<size_t>(next));
    tree->root_ref = 0;
    for (size_t i = 0; i < n; ++i) {
      const Node& node = nodes[i];
      if (node.dim == -1) continue;
      const Node& a = nodes[static_cast<size_t>(node.a)];
      const Node& b = nodes[static_cast<size_t>(node.b)];
      Packed& p = tree->packed[static_cast<size_t>(packed_id[i])];
      p.cut = node.cut;
      p.dim = node.dim;
      p.a = a.dim == -1 ? ~a.a : leaves[static_cast<size_t>(node.a)];
      p.b = b.dim == -1 ? ~b.a : packed_id[static_cast<size_t>(node.b)];
    }
  }

  // FLANN's divideTree/meanSplit/planeSplit. `columns` is the column-major copy of the rows
  // (columns[d * rows + r] = element d of row r).
  int Divide(const DescriptorSet& data, const Metric& metric, const float* columns, int* ind,
             int count, Rng* rng, Tree* tree) {
    const int id = static_cast<int>(tree->nodes.size());
    tree->nodes.emplace_back();
    if (count == 1) {
      tree->nodes[static_cast<size_t>(id)].a = ind[0];
      return id;
    }
    const int cols = data.cols();
    // Mean and variance on the first (random) 100 points.
    const int samples = std::min(count, 100);
    std::vector<double>& mean = build_mean_;
    std::vector<double>& var = build_var_;
    mean.assign(static_cast<size_t>(cols), 0.0);
    var.assign(static_cast<size_t>(cols), 0.0);
    if (data.type == DescriptorType::kFloat32) {
      MeanAndVariance(reinterpret_cast<const float*>(data.mat.data), data.mat.step1(), ind, samples,
                      cols, mean.data(), var.data());
    } else {
      MeanAndVariance(data.mat.data, data.mat.step1(), ind, samples, cols, mean.data(), var.data());
    }
    // One of the (up to) 5 dimensions of highest variance, at random (ties: lower dimension), in
    // decreasing order (the order a partial sort gives). Dimensions are scanned in increasing
    // order, so a later one goes before a kept one only with a strictly higher variance.
    const int top = std::min(cols, 5);
    int dims[5] = {0, 0, 0, 0, 0};
    int kept = 0;
    for (int d = 0; d < cols; ++d) {
      const double v = var[static_cast<size_t>(d)];
      if (kept == top && !(v > var[static_cast<size_t>(dims[top - 1])])) continue;
      int pos = kept < top ? kept++ : top - 1;
      while (pos > 0 && v > var[static_cast<size_t>(dims[pos - 1])]) {
        dims[pos] = dims[pos - 1];
        --pos;
      }
      dims[pos] = d;
    }
    const int dim = dims[rng->Uniform(static_cast<uint32_t>(top))];
    const float cut = static_cast<float>(mean[static_cast<size_t>(dim)]);
    const float* column = columns + static_cast<size_t>(dim) * static_cast<size_t>(data.rows());
    // planeSplit: [0, lim1) < cut, [lim1, lim2) == cut, [lim2, count) > cut.
    int left = 0;
    int right = count - 1;
    for (;;) {
      while (left <= right && column[ind[left]] < cut) ++left;
      while (left <= right && column[ind[right]] >= cut) --right;
      if (left > right) break;
      std::swap(ind[left], ind[right]);
      ++left;
      --right;
    }
    const int lim1 = left;
    right = count - 1;
    for (;;) {
      while (left <= right && column[ind[left]] <= cut) ++left;
      while (left <= right && column[ind[right]] > cut) --right;
      if (left > right) break;
      std::swap(ind[left], ind[right]);
      ++left;
      --right;
    }
    const int lim2 = left;
    int split = 0;
    if (lim1 > count / 2) {
      split = lim1;
    } else if (lim2 < count / 2) {
      split = lim2;
    } else {
      split = count / 2;
    }
    // All remaining points identical along `dim`: split in the middle to stay balanced.
    if (lim1 == count || lim2 == 0) split = count / 2;
    const int a = Divide(data, metric, columns, ind, split, rng, tree);
    const int b = Divide(data, metric, columns, ind + split, count - split, rng, tree);
    Node& node = tree->nodes[static_cast<size_t>(id)];
    node.dim = dim;
    node.cut = cut;
    node.a = a;
    node.b = b;
    return id;
  }

  // Mean and (unnormalized) variance of each of `cols` dimensions over rows ind[0..samples), in
  // double, summed in row order (FLANN's meanSplit).
  template <typename T>
  static void MeanAndVariance(const T* base, size_t row_step, const int* ind, int samples, int cols,
                              double* mean, double* var) {
    for (int j = 0; j < samples; ++j) {
      const T* row = base + static_cast<size_t>(ind[j]) * row_step;
      for (int d = 0; d < cols; ++d) mean[d] += static_cast<double>(row[d]);
    }
    for (int d = 0; d < cols; ++d) mean[d] /= samples;
    for (int j = 0; j < samples; ++j) {
      const T* row = base + static_cast<size_t>(ind[j]) * row_step;
      for (int d = 0; d < cols; ++d) {
        const double diff = static_cast<double>(row[d]) - mean[d];
        var[d] += diff * diff;
      }
    }
  }

  // Sets node_shift_ so that every serialized node id >> node_shift_ fits in 26 bits (KdBranch).
  void SetNodeShift() {
    size_t max_nodes = 0;
    for (const Tree& tree : trees_) max_nodes = std::max(max_nodes, tree.nodes.size());
    node_shift_ = 0;
    while ((max_nodes >> node_shift_) > (size_t{1} << 26)) ++node_shift_;
  }

  std::vector<Tree> trees_;
  int node_shift_ = 0;
  std::vector<double> build_mean_, build_var_;  // Divide()'s scratch.
};

// ------------------------------------------------------------------------------------------------
// Hierarchical clustering trees (FLANN's HierarchicalClusteringIndex).
class HierarchicalIndex final : public NnIndex {
 public:
  // A node: its centre row `pivot`; internal nodes have `num_children` > 0 children stored at
  // first_child..first_child+num_children-1 (ids greater than its own); leaves hold the rows
  // ind[begin..end).
  struct Node {
    int32_t pivot = 0;
    int32_t first_child = 0;
    int32_t num_children = 0;
    int32_t begin = 0;
    int32_t end = 0;
  };
  struct Tree {
    std::vector<Node> nodes;
    std::vector<int32_t> ind;  // A permutation of the rows; leaves index ranges of it.
  };

  static std::unique_ptr<HierarchicalIndex> Build(const DescriptorSet& data, const Metric& metric,
                                                  int num_trees, int branching, int leaf_size,
                                                  uint64_t seed) {
    auto index = std::make_unique<HierarchicalIndex>();
    index->branching_ = branching;
    index->leaf_size_ = leaf_size;
    index->trees_.resize(static_cast<size_t>(num_trees));
    for (int t = 0; t < num_trees; ++t) {
      Rng rng = StreamRng(seed, static_cast<uint64_t>(t));
      Tree& tree = index->trees_[static_cast<size_t>(t)];
      tree.ind.resize(static_cast<size_t>(data.rows()));
      std::iota(tree.ind.begin(), tree.ind.end(), 0);
      if (data.rows() == 0) continue;
      tree.nodes.emplace_back();
      tree.nodes[0].pivot = 0;
      index->Cluster(data, metric, 0, 0, data.rows(), &rng, &tree);
    }
    return index;
  }

  static Expected<std::unique_ptr<HierarchicalIndex>> Load(ByteReader* in,
                                                           const DescriptorSet& data) {
    auto index = std::make_unique<HierarchicalIndex>();
    uint32_t branching = 0;
    uint32_t leaf_size = 0;
    uint32_t num_trees = 0;
    if (!in->U32(&branching) || !in->U32(&leaf_size) || !in->U32(&num_trees)) {
      return Truncated("hierarchical parameters");
    }
    if (branching < 2 || branching > 1024 || leaf_size < branching || leaf_size > (1u << 30) ||
        num_trees < 1 || num_trees > 64) {
      return Invalid("hierarchical parameters out of range");
    }
    index->branching_ = static_cast<int>(branching);
    index->leaf_size_ = static_cast<int>(leaf_size);
    index->trees_.resize(num_trees);
    const int rows = data.rows();
    for (Tree& tree : index->trees_) {
      uint32_t num_nodes = 0;
      if (!in->U32(&num_nodes)) return Truncated("hierarchical node count");
      if (num_nodes > (rows == 0 ? 0u : 2u * static_cast<uint32_t>(rows))) {
        return Invalid("hierarchical node count exceeds twice the rows");
      }
      if (rows > 0 && num_nodes == 0) return Invalid("hierarchical tree without nodes");
      if (in->remaining() / 20 < num_nodes) return Truncated("hierarchical nodes");
      tree.nodes.resize(num_nodes);
      for (uint32_t i = 0; i < num_nodes; ++i) {
        Node& n = tree.nodes[i];
        in->I32(&n.pivot);
        in->I32(&n.first_child);
        in->I32(&n.num_children);
        in->I32(&n.begin);
        in->I32(&n.end);
        if (n.pivot < 0 || n.pivot >= rows) return Invalid("hierarchical pivot out of range");
        if (n.num_children < 0 || n.num_children > index->branching_) {
          return Invalid("hierarchical child count out of range");
        }
        if (n.num_children > 0 &&
            (n.first_child <= static_cast<int32_t>(i) ||
             static_cast<int64_t>(n.first_child) + n.num_children > num_nodes)) {
          return Invalid("hierarchical child index out of range");
        }
        if (n.begin < 0 || n.end < n.begin || n.end > rows) {
          return Invalid("hierarchical leaf range out of range");
        }
      }
      if (!ReadIds(in, static_cast<size_t>(rows), &tree.ind)) {
        return Truncated("hierarchical permutation");
      }
      if (!ValidIds(tree.ind, rows)) return Invalid("hierarchical row index out of range");
    }
    return index;
  }

  void Serialize(ByteWriter* out) const override {
    out->U32(static_cast<uint32_t>(branching_));
    out->U32(static_cast<uint32_t>(leaf_size_));
    out->U32(static_cast<uint32_t>(trees_.size()));
    for (const Tree& tree : trees_) {
      out->U32(static_cast<uint32_t>(tree.nodes.size()));
      for (const Node& n : tree.nodes) {
        out->I32(n.pivot);
        out->I32(n.first_child);
        out->I32(n.num_children);
        out->I32(n.begin);
        out->I32(n.end);
      }
      for (int32_t id : tree.ind) out->I32(id);
    }
  }

  void Search(const DescriptorSet& data, const Metric& metric, const uint8_t* query, int checks,
              Scratch* scratch, KnnResult* result) const override {
    if (data.rows() == 0) return;
    MinHeap<Branch> queue(&scratch->branches);
    int checked = 0;
    for (int t = 0; t < static_cast<int>(trees_.size()); ++t) {
      FindNn(data, metric, query, t, 0, checks, &checked, &queue, scratch, result);
    }
    while (!queue.empty() && (checked < checks || !result->full())) {
      const Branch branch = queue.pop();
      FindNn(data, metric, query, branch.tree, branch.node, checks, &checked, &queue, scratch,
             result);
    }
  }

 private:
  void Cluster(const DescriptorSet& data, const Metric& metric, int node_id, int begin, int end,
               Rng* rng, Tree* tree) {
    int32_t* ind = tree->ind.data();
    const int count = end - begin;
    tree->nodes[static_cast<size_t>(node_id)].begin = begin;
    tree->nodes[static_cast<size_t>(node_id)].end = end;
    if (count <= leaf_size_) return;
    // `branching_` distinct random centres: a partial Fisher-Yates shuffle of the range.
    for (int c = 0; c < branching_; ++c) {
      const int pick = begin + c + static_cast<int>(rng->Uniform(static_cast<uint32_t>(count - c)));
      std::swap(ind[begin + c], ind[pick]);
    }
    std::vector<int32_t> centres(ind + begin, ind + begin + branching_);
    std::vector<int> label(static_cast<size_t>(count));
    std::vector<int> sizes(static_cast<size_t>(branching_), 0);
    for (int j = 0; j < count; ++j) {
      const uint8_t* row = data.Row(ind[begin + j]);
      int best = 0;
      float best_distance = std::numeric_limits<float>::infinity();
      for (int c = 0; c < branching_; ++c) {
        const float d = metric(row, data.Row(centres[static_cast<size_t>(c)]));
        if (d < best_distance) {
          best_distance = d;
          best = c;
        }
      }
      label[static_cast<size_t>(j)] = best;
      ++sizes[static_cast<size_t>(best)];
    }
    int non_empty = 0;
    for (int s : sizes) non_empty += s > 0 ? 1 : 0;
    // All centres equal (duplicate descriptors): no split possible, keep a (large) leaf.
    if (non_empty < 2) return;
    // Group the range by cluster (stable).
    std::vector<int> offset(static_cast<size_t>(branching_) + 1, 0);
    for (int c = 0; c < branching_; ++c) {
      offset[static_cast<size_t>(c) + 1] =
          offset[static_cast<size_t>(c)] + sizes[static_cast<size_t>(c)];
    }
    std::vector<int32_t> grouped(static_cast<size_t>(count));
    std::vector<int> fill(offset.begin(), offset.end() - 1);
    for (int j = 0; j < count; ++j) {
      grouped[static_cast<size_t>(fill[static_cast<size_t>(label[static_cast<size_t>(j)])]++)] =
          ind[begin + j];
    }
    std::copy(grouped.begin(), grouped.end(), ind + begin);
    const int first_child = static_cast<int>(tree->nodes.size());
    tree->nodes[static_cast<size_t>(node_id)].first_child = first_child;
    tree->nodes[static_cast<size_t>(node_id)].num_children = non_empty;
    int child = first_child;
    for (int c = 0; c < branching_; ++c) {
      if (sizes[static_cast<size_t>(c)] == 0) continue;
      tree->nodes.emplace_back();
      tree->nodes.back().pivot = centres[static_cast<size_t>(c)];
      ++child;
    }
    child = first_child;
    for (int c = 0; c < branching_; ++c) {
      if (sizes[static_cast<size_t>(c)] == 0) continue;
      Cluster(data, metric, child, begin + offset[static_cast<size_t>(c)],
              begin + offset[static_cast<size_t>(c) + 1], rng, tree);
      ++child;
    }
  }

  void FindNn(const DescriptorSet& data, const Metric& metric, const uint8_t* query, int t,
              int node_id, int checks, int* checked, MinHeap<Branch>* queue, Scratch* scratch,
              KnnResult* result) const {
    const Tree& tree = trees_[static_cast<size_t>(t)];
    for (;;) {
      const Node& node = tree.nodes[static_cast<size_t>(node_id)];
      if (node.num_children == 0) {
        if (*checked >= checks && result->full()) return;
        for (int j = node.begin; j < node.end; ++j) {
          const int row = tree.ind[static_cast<size_t>(j)];
          if (!scratch->Visit(row)) continue;
          result->Add(metric(query, data.Row(row)), row);
          ++*checked;
        }
        return;
      }
      int best = node.first_child;
      float best_distance = std::numeric_limits<float>::infinity();
      float distances[1024];
      for (int c = 0; c < node.num_children; ++c) {
        const int child = node.first_child + c;
        distances[c] = metric(query, data.Row(tree.nodes[static_cast<size_t>(child)].pivot));
        if (distances[c] < best_distance) {
          best_distance = distances[c];
          best = child;
        }
      }
      for (int c = 0; c < node.num_children; ++c) {
        const int child = node.first_child + c;
        if (child != best) queue->push(Branch{distances[c], t, child});
      }
      node_id = best;
    }
  }

 public:
  int branching() const { return branching_; }
  int leaf_size() const { return leaf_size_; }

 private:
  int branching_ = 32;
  int leaf_size_ = 100;
  std::vector<Tree> trees_;
};

// ------------------------------------------------------------------------------------------------
// Multi-probe LSH for binary descriptors (FLANN's LshIndex).
class LshIndex final : public NnIndex {
 public:
  struct Table {
    std::vector<uint32_t> bits;  // key_bits bit positions of the descriptor, key bit i = bits[i].
    std::vector<uint32_t> keys;  // Distinct keys, increasing.
    std::vector<uint32_t> offsets;  // keys.size() + 1 offsets into ids, non-decreasing, 0..rows.
    std::vector<int32_t> ids;       // Rows grouped by key, increasing within a bucket.
    // Open-addressing lookup key -> bucket, derived from `keys` in O(buckets) after building or
    // loading (not serialized). Slots hold bucket + 1, 0 = empty.
    std::vector<uint32_t> slots;
    uint32_t slot_mask = 0;

    static uint32_t Hash(uint32_t key) {
      uint32_t h = key * 0x9E3779B1u;
      return h ^ (h >> 16);
    }
    void MakeLookup() {
      size_t capacity = 16;
      while (capacity < 2 * keys.size()) capacity *= 2;
      slots.assign(capacity, 0);
      slot_mask = static_cast<uint32_t>(capacity - 1);
      for (size_t b = 0; b < keys.size(); ++b) {
        uint32_t s = Hash(keys[b]) & slot_mask;
        while (slots[s] != 0) s = (s + 1) & slot_mask;
        slots[s] = static_cast<uint32_t>(b + 1);
      }
    }
    // The bucket of `key`, or -1.
    int64_t Find(uint32_t key) const {
      for (uint32_t s = Hash(key) & slot_mask;; s = (s + 1) & slot_mask) {
        const uint32_t v = slots[s];
        if (v == 0) return -1;
        if (keys[v - 1] == key) return static_cast<int64_t>(v - 1);
      }
    }
  };

  static std::unique_ptr<LshIndex> Build(const DescriptorSet& data, int num_tables, int key_bits,
                                         int multi_probe, uint64_t seed) {
    auto index = std::make_unique<LshIndex>();
    index->key_bits_ = key_bits;
    index->multi_probe_ = multi_probe;
    const uint32_t total_bits = static_cast<uint32_t>(data.cols()) * 8;
    index->tables_.resize(static_cast<size_t>(num_tables));
    for (int t = 0; t < num_tables; ++t) {
      Rng rng = StreamRng(seed, static_cast<uint64_t>(t));
      Table& table = index->tables_[static_cast<size_t>(t)];
      std::vector<uint32_t> perm(total_bits);
      std::iota(perm.begin(), perm.end(), 0u);
      for (int i = 0; i < key_bits; ++i) {
        const uint32_t pick = static_cast<uint32_t>(i) + rng.Uniform(total_bits - i);
        std::swap(perm[static_cast<size_t>(i)], perm[pick]);
      }
      table.bits.assign(perm.begin(), perm.begin() + key_bits);
      std::vector<std::pair<uint32_t, int32_t>> entries(static_cast<size_t>(data.rows()));
      for (int r = 0; r < data.rows(); ++r) {
        entries[static_cast<size_t>(r)] = {Key(table, data.Row(r)), r};
      }
      std::sort(entries.begin(), entries.end());
      for (size_t i = 0; i < entries.size(); ++i) {
        if (i == 0 || entries[i].first != entries[i - 1].first) {
          table.keys.push_back(entries[i].first);
          table.offsets.push_back(static_cast<uint32_t>(i));
        }
        table.ids.push_back(entries[i].second);
      }
      table.offsets.push_back(static_cast<uint32_t>(entries.size()));
    }
    index->MakeMasks();
    for (Table& table : index->tables_) table.MakeLookup();
    return index;
  }

  static Expected<std::unique_ptr<LshIndex>> Load(ByteReader* in, const DescriptorSet& data) {
    auto index = std::make_unique<LshIndex>();
    uint32_t num_tables = 0;
    uint32_t key_bits = 0;
    uint32_t multi_probe = 0;
    if (!in->U32(&num_tables) || !in->U32(&key_bits) || !in->U32(&multi_probe)) {
      return Truncated("LSH parameters");
    }
    const uint32_t total_bits = static_cast<uint32_t>(data.cols()) * 8;
    if (num_tables < 1 || num_tables > 64 || key_bits < 1 || key_bits > 32 ||
        key_bits > total_bits || multi_probe > 3) {
      return Invalid("LSH parameters out of range");
    }
    index->key_bits_ = static_cast<int>(key_bits);
    index->multi_probe_ = static_cast<int>(multi_probe);
    const uint32_t rows = static_cast<uint32_t>(data.rows());
    index->tables_.resize(num_tables);
    for (Table& table : index->tables_) {
      if (in->remaining() / 4 < key_bits) return Truncated("LSH bit positions");
      table.bits.resize(key_bits);
      for (uint32_t& b : table.bits) {
        in->U32(&b);
        if (b >= total_bits) return Invalid("LSH bit position out of range");
      }
      uint32_t num_keys = 0;
      if (!in->U32(&num_keys)) return Truncated("LSH bucket count");
      if (num_keys > rows) return Invalid("LSH bucket count exceeds the rows");
      if (in->remaining() / 4 < 2 * static_cast<size_t>(num_keys) + 1) {
        return Truncated("LSH buckets");
      }
      table.keys.resize(num_keys);
      for (size_t i = 0; i < num_keys; ++i) {
        in->U32(&table.keys[i]);
        if (i > 0 && table.keys[i] <= table.keys[i - 1]) return Invalid("LSH keys not increasing");
      }
      table.offsets.resize(static_cast<size_t>(num_keys) + 1);
      for (size_t i = 0; i <= num_keys; ++i) {
        in->U32(&table.offsets[i]);
        if (i > 0 && table.offsets[i] <= table.offsets[i - 1]) {
          return Invalid("LSH bucket offsets not increasing");
        }
      }
      if (table.offsets.front() != 0 || table.offsets.back() != rows) {
        return Invalid("LSH bucket offsets do not cover the rows");
      }
      if (!ReadIds(in, rows, &table.ids)) return Truncated("LSH bucket rows");
      if (!ValidIds(table.ids, static_cast<int>(rows))) return Invalid("LSH row out of range");
    }
    index->MakeMasks();
    for (Table& table : index->tables_) table.MakeLookup();
    return index;
  }

  void Serialize(ByteWriter* out) const override {
    out->U32(static_cast<uint32_t>(tables_.size()));
    out->U32(static_cast<uint32_t>(key_bits_));
    out->U32(static_cast<uint32_t>(multi_probe_));
    for (const Table& table : tables_) {
      for (uint32_t b : table.bits) out->U32(b);
      out->U32(static_cast<uint32_t>(table.keys.size()));
      for (uint32_t k : table.keys) out->U32(k);
      for (uint32_t o : table.offsets) out->U32(o);
      for (int32_t id : table.ids) out->I32(id);
    }
  }

  // LSH compares every row found in the probed buckets; `checks` does not apply (as in FLANN).
  void Search(const DescriptorSet& data, const Metric& metric, const uint8_t* query, int checks,
              Scratch* scratch, KnnResult* result) const override {
    for (const Table& table : tables_) {
      const uint32_t key = Key(table, query);
      for (uint32_t mask : masks_) {
        const int64_t found = table.Find(key ^ mask);
        if (found < 0) continue;
        const size_t bucket = static_cast<size_t>(found);
        for (uint32_t j = table.offsets[bucket]; j < table.offsets[bucket + 1]; ++j) {
          const int row = table.ids[j];
          if (!scratch->Visit(row)) continue;
          result->Add(metric(query, data.Row(row)), row);
        }
      }
    }
  }

 private:
  static uint32_t Key(const Table& table, const uint8_t* row) {
    uint32_t key = 0;
    for (size_t i = 0; i < table.bits.size(); ++i) {
      const uint32_t b = table.bits[i];
      key |= static_cast<uint32_t>((row[b >> 3] >> (b & 7)) & 1u) << i;
    }
    return key;
  }

  // All masks of at most multi_probe_ set bits among key_bits_ (FLANN's fill_xor_mask), in a
  // fixed order: by weight, then lexicographically.
  void MakeMasks() {
    masks_.clear();
    masks_.push_back(0);
    std::vector<uint32_t> previous = {0};
    for (int level = 1; level <= multi_probe_; ++level) {
      std::vector<uint32_t> next;
      for (uint32_t m : previous) {
        const int highest = m == 0 ? -1 : 31 - __builtin_clz(m);
        for (int b = highest + 1; b < key_bits_; ++b) next.push_back(m | (1u << b));
      }
      masks_.insert(masks_.end(), next.begin(), next.end());
      previous = std::move(next);
    }
  }

 public:
  int num_tables() const { return static_cast<int>(tables_.size()); }
  int key_bits() const { return key_bits_; }
  int multi_probe() const { return multi_probe_; }

 private:
  int key_bits_ = 20;
  int multi_probe_ = 2;
  std::vector<Table> tables_;
  std::vector<uint32_t> masks_;
};

// ------------------------------------------------------------------------------------------------
// Blob container (docs/features.md, "Matcher index blob").
constexpr char kMagic[8] = {'H', 'L', 'M', 'N', 'N', 'I', 'D', 'X'};
constexpr uint32_t kVersion = 1;
constexpr size_t kHeaderBytes = 80;

uint32_t AlgorithmCode(MatchAlgorithm a) {
  switch (a) {
    case MatchAlgorithm::kBruteForce:
      return 1;
    case MatchAlgorithm::kFlannKdTree:
      return 2;
    case MatchAlgorithm::kFlannLsh:
      return 3;
    case MatchAlgorithm::kFlannHierarchical:
      return 4;
  }
  return 0;
}

// The same numbers as featuredb::DescriptorType.
uint32_t DescriptorCode(DescriptorType t) {
  switch (t) {
    case DescriptorType::kFloat32:
      return 1;
    case DescriptorType::kUint8:
      return 2;
    case DescriptorType::kBinary:
      return 3;
  }
  return 0;
}

uint64_t DescriptorChecksum(const cv::Mat& mat) {
  Xxh3Hasher hasher;
  const size_t row_bytes = mat.cols * mat.elemSize();
  for (int r = 0; r < mat.rows; ++r) hasher.Update(mat.ptr(r), row_bytes);
  return hasher.Digest();
}

Status CheckMatrix(const cv::Mat& mat, DescriptorType type, const char* what) {
  if (type != DescriptorType::kFloat32 && type != DescriptorType::kUint8 &&
      type != DescriptorType::kBinary) {
    return Status::InvalidArgument(std::string(what) + ": unknown descriptor type");
  }
  if (mat.dims != 2 || mat.channels() != 1 || mat.type() != DescriptorMatType(type)) {
    return Status::InvalidArgument(std::string(what) + " must be a single-channel " +
                                   (type == DescriptorType::kFloat32 ? "CV_32F" : "CV_8U") +
                                   " matrix for " + DescriptorTypeName(type) +
                                   " descriptors, got OpenCV type " + std::to_string(mat.type()));
  }
  if (mat.cols < 1) return Status::InvalidArgument(std::string(what) + " has no columns");
  return Status::Ok();
}

Status CheckAlgorithmFits(MatchAlgorithm algorithm, DescriptorType type) {
  if (algorithm == MatchAlgorithm::kFlannKdTree && type == DescriptorType::kBinary) {
    return Status::InvalidArgument(
        "MatcherOptions.algorithm flann_kdtree needs float32 or uint8 descriptors; use "
        "flann_lsh or flann_hierarchical for binary ones");
  }
  if (algorithm == MatchAlgorithm::kFlannLsh && type != DescriptorType::kBinary) {
    return Status::InvalidArgument(
        "MatcherOptions.algorithm flann_lsh needs binary descriptors; use flann_kdtree for "
        "float32/uint8 ones");
  }
  return Status::Ok();
}

}  // namespace

// ------------------------------------------------------------------------------------------------
class Matcher::Impl {
 public:
  MatcherOptions options;
  DescriptorSet data;
  Metric metric{DescriptorType::kFloat32, 0};
  uint64_t descriptor_checksum = 0;
  std::unique_ptr<NnIndex> index;

  // Searches rows [0, queries.rows) in parallel chunks; chunking does not change the results.
  std::vector<std::vector<Neighbor>> Knn(const cv::Mat& queries, int k, int checks) const {
    std::vector<std::vector<Neighbor>> out(static_cast<size_t>(queries.rows));
    const int chunks = std::max(1, std::min(queries.rows, 4 * std::max(1, cv::getNumThreads())));
    cv::parallel_for_(cv::Range(0, chunks), [&](const cv::Range& range) {
      Scratch scratch;
      for (int c = range.start; c < range.end; ++c) {
        const int begin = static_cast<int>(static_cast<int64_t>(queries.rows) * c / chunks);
        const int end = static_cast<int>(static_cast<int64_t>(queries.rows) * (c + 1) / chunks);
        index->SearchRows(data, metric, queries, begin, end, checks, k, &scratch, &out);
      }
    });
    return out;
  }
};

const char* MatchAlgorithmName(MatchAlgorithm algorithm) {
  switch (algorithm) {
    case MatchAlgorithm::kBruteForce:
      return "brute_force";
    case MatchAlgorithm::kFlannKdTree:
      return "flann_kdtree";
    case MatchAlgorithm::kFlannLsh:
      return "flann_lsh";
    case MatchAlgorithm::kFlannHierarchical:
      return "flann_hierarchical";
  }
  return "unknown";
}

Expected<MatchAlgorithm> MatchAlgorithmFromName(const std::string& name) {
  for (MatchAlgorithm a : {MatchAlgorithm::kBruteForce, MatchAlgorithm::kFlannKdTree,
                           MatchAlgorithm::kFlannLsh, MatchAlgorithm::kFlannHierarchical}) {
    if (name == MatchAlgorithmName(a)) return a;
  }
  return Status::InvalidArgument(
      "unknown match algorithm '" + name +
      "' (expected brute_force, flann_kdtree, flann_lsh or flann_hierarchical)");
}

Status MatcherOptions::Check() const {
  auto bad = [](const std::string& field, const std::string& allowed, double value) {
    std::ostringstream message;
    message.precision(17);
    message << "MatcherOptions." << field << " must be " << allowed << ", got " << value;
    return Status::InvalidArgument(message.str());
  };
  if (AlgorithmCode(algorithm) == 0) {
    return Status::InvalidArgument("MatcherOptions.algorithm is not known");
  }
  if (num_trees < 1 || num_trees > 64) return bad("num_trees", "in 1..64", num_trees);
  if (checks < 1) return bad("checks", ">= 1", checks);
  if (lsh_tables < 1 || lsh_tables > 64) return bad("lsh_tables", "in 1..64", lsh_tables);
  if (lsh_key_bits < 1 || lsh_key_bits > 32) return bad("lsh_key_bits", "in 1..32", lsh_key_bits);
  if (lsh_multi_probe < 0 || lsh_multi_probe > 3) {
    return bad("lsh_multi_probe", "in 0..3", lsh_multi_probe);
  }
  if (hierarchical_branching < 2 || hierarchical_branching > 1024) {
    return bad("hierarchical_branching", "in 2..1024", hierarchical_branching);
  }
  if (hierarchical_leaf_size < hierarchical_branching || hierarchical_leaf_size > (1 << 30)) {
    return bad("hierarchical_leaf_size", ">= hierarchical_branching and <= 2^30",
               hierarchical_leaf_size);
  }
  if (!(ratio > 0.0 && ratio <= 1.0)) return bad("ratio", "in (0, 1]", ratio);
  if (!(min_distance_factor == 0.0 ||
        (min_distance_factor >= 1.0 && std::isfinite(min_distance_factor)))) {
    return bad("min_distance_factor", "0 (off) or a finite number >= 1", min_distance_factor);
  }
  if (!(min_distance_floor >= 0.0) || !std::isfinite(min_distance_floor)) {
    return bad("min_distance_floor", "finite and >= 0", min_distance_floor);
  }
  return Status::Ok();
}

Expected<Matcher> Matcher::Build(const cv::Mat& train, DescriptorType type,
                                 const MatcherOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(CheckMatrix(train, type, "Matcher::Build: train descriptors"));
  HELIMAP_RETURN_IF_ERROR(CheckAlgorithmFits(options.algorithm, type));
  if (options.algorithm == MatchAlgorithm::kFlannLsh && options.lsh_key_bits > train.cols * 8) {
    return Status::InvalidArgument(
        "MatcherOptions.lsh_key_bits (" + std::to_string(options.lsh_key_bits) +
        ") exceeds the descriptor bits (" + std::to_string(train.cols * 8) + ")");
  }
  auto impl = std::make_shared<Impl>();
  impl->options = options;
  impl->data.mat = train;
  impl->data.type = type;
  impl->metric = Metric{type, train.cols};
  impl->descriptor_checksum = DescriptorChecksum(train);
  switch (options.algorithm) {
    case MatchAlgorithm::kBruteForce:
      impl->index = std::make_unique<BruteForceIndex>();
      break;
    case MatchAlgorithm::kFlannKdTree:
      impl->index = KdTreeIndex::Build(impl->data, impl->metric, options.num_trees, options.seed);
      break;
    case MatchAlgorithm::kFlannLsh:
      impl->index = LshIndex::Build(impl->data, options.lsh_tables, options.lsh_key_bits,
                                    options.lsh_multi_probe, options.seed);
      break;
    case MatchAlgorithm::kFlannHierarchical:
      impl->index = HierarchicalIndex::Build(impl->data, impl->metric, options.num_trees,
                                             options.hierarchical_branching,
                                             options.hierarchical_leaf_size, options.seed);
      break;
  }
  return Matcher(std::move(impl));
}

Expected<std::vector<uint8_t>> Matcher::SerializeIndex() const {
  ByteWriter payload;
  const MatcherOptions& o = impl_->options;
  if (o.algorithm == MatchAlgorithm::kFlannKdTree) payload.U32(0);  // Reserved: leaf size 1.
  impl_->index->Serialize(&payload);
  // Build parameters that the payload does not hold are recorded after it.
  payload.U32(static_cast<uint32_t>(o.num_trees));

  ByteWriter blob;
  blob.Raw(kMagic, sizeof(kMagic));
  blob.U32(kVersion);
  blob.U32(AlgorithmCode(o.algorithm));
  blob.U32(DescriptorCode(impl_->data.type));
  blob.U32(0);
  blob.U64(static_cast<uint64_t>(impl_->data.rows()));
  blob.U64(static_cast<uint64_t>(impl_->data.cols()));
  blob.U64(o.seed);
  blob.U64(impl_->descriptor_checksum);
  blob.U64(payload.bytes().size());
  blob.U64(Xxh3_64(payload.bytes().data(), payload.bytes().size()));
  blob.U64(Xxh3_64(blob.bytes().data(), blob.bytes().size()));
  blob.Raw(payload.bytes().data(), payload.bytes().size());
  return std::move(blob.bytes());
}

Expected<Matcher> Matcher::Load(const uint8_t* data, size_t size, const cv::Mat& train,
                                DescriptorType type, const MatcherOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(CheckMatrix(train, type, "Matcher::Load: train descriptors"));
  if (data == nullptr || size < kHeaderBytes) {
    return Status::Corruption("matcher index blob: " + std::to_string(size) +
                              " bytes, shorter than its 80-byte header");
  }
  if (std::memcmp(data, kMagic, sizeof(kMagic)) != 0) {
    return Status::Corruption("matcher index blob: bad magic (not a helimap matcher index)");
  }
  ByteReader header(data + 8, kHeaderBytes - 8);
  uint32_t version = 0;
  uint32_t algorithm_code = 0;
  uint32_t descriptor_code = 0;
  uint32_t reserved = 0;
  uint64_t rows = 0;
  uint64_t cols = 0;
  uint64_t seed = 0;
  uint64_t descriptor_checksum = 0;
  uint64_t payload_size = 0;
  uint64_t payload_checksum = 0;
  uint64_t header_checksum = 0;
  header.U32(&version);
  header.U32(&algorithm_code);
  header.U32(&descriptor_code);
  header.U32(&reserved);
  header.U64(&rows);
  header.U64(&cols);
  header.U64(&seed);
  header.U64(&descriptor_checksum);
  header.U64(&payload_size);
  header.U64(&payload_checksum);
  header.U64(&header_checksum);
  if (Xxh3_64(data, kHeaderBytes - 8) != header_checksum) {
    return Status::Corruption("matcher index blob: header checksum mismatch");
  }
  if (version != kVersion) {
    return Status::Unsupported("matcher index blob: version " + std::to_string(version) +
                               ", this build reads version " + std::to_string(kVersion));
  }
  if (payload_size != size - kHeaderBytes) {
    return Status::Corruption("matcher index blob: payload size " + std::to_string(payload_size) +
                              " does not match the " + std::to_string(size - kHeaderBytes) +
                              " bytes after the header (truncated or padded)");
  }
  const uint8_t* payload = data + kHeaderBytes;
  if (Xxh3_64(payload, payload_size) != payload_checksum) {
    return Status::Corruption("matcher index blob: payload checksum mismatch");
  }
  if (algorithm_code != AlgorithmCode(options.algorithm)) {
    return Status::InvalidArgument(std::string("Matcher::Load: the blob holds another algorithm "
                                               "than MatcherOptions.algorithm = ") +
                                   MatchAlgorithmName(options.algorithm));
  }
  if (descriptor_code != DescriptorCode(type)) {
    return Status::FailedPrecondition(
        std::string("Matcher::Load: the index was built for another descriptor type than ") +
        DescriptorTypeName(type));
  }
  if (rows != static_cast<uint64_t>(train.rows) || cols != static_cast<uint64_t>(train.cols)) {
    return Status::FailedPrecondition("Matcher::Load: the index was built for " +
                                      std::to_string(rows) + "x" + std::to_string(cols) +
                                      " descriptors, got " + std::to_string(train.rows) + "x" +
                                      std::to_string(train.cols));
  }
  auto impl = std::make_shared<Impl>();
  impl->options = options;
  impl->options.seed = seed;
  impl->data.mat = train;
  impl->data.type = type;
  impl->metric = Metric{type, train.cols};
  impl->descriptor_checksum = DescriptorChecksum(train);
  if (impl->descriptor_checksum != descriptor_checksum) {
    return Status::FailedPrecondition(
        "Matcher::Load: the train descriptors differ from those the index was built for "
        "(content checksum mismatch)");
  }
  ByteReader in(payload, payload_size);
  switch (options.algorithm) {
    case MatchAlgorithm::kBruteForce:
      impl->index = std::make_unique<BruteForceIndex>();
      break;
    case MatchAlgorithm::kFlannKdTree: {
      uint32_t leaf = 0;
      if (!in.U32(&leaf)) return Truncated("kd-tree reserved word");
      if (leaf != 0) return Invalid("kd-tree reserved word is not 0");
      HELIMAP_ASSIGN_OR_RETURN(auto index, KdTreeIndex::Load(&in, impl->data));
      impl->index = std::move(index);
      break;
    }
    case MatchAlgorithm::kFlannLsh: {
      HELIMAP_ASSIGN_OR_RETURN(auto index, LshIndex::Load(&in, impl->data));
      impl->options.lsh_tables = index->num_tables();
      impl->options.lsh_key_bits = index->key_bits();
      impl->options.lsh_multi_probe = index->multi_probe();
      impl->index = std::move(index);
      break;
    }
    case MatchAlgorithm::kFlannHierarchical: {
      HELIMAP_ASSIGN_OR_RETURN(auto index, HierarchicalIndex::Load(&in, impl->data));
      impl->options.hierarchical_branching = index->branching();
      impl->options.hierarchical_leaf_size = index->leaf_size();
      impl->index = std::move(index);
      break;
    }
  }
  uint32_t num_trees = 0;
  if (!in.U32(&num_trees)) return Truncated("build parameters");
  if (in.remaining() != 0) return Invalid("trailing bytes after the payload");
  if (num_trees < 1 || num_trees > 64) return Invalid("num_trees out of range");
  impl->options.num_trees = static_cast<int>(num_trees);
  return Matcher(std::move(impl));
}

Expected<std::vector<std::vector<Neighbor>>> Matcher::KnnSearch(const cv::Mat& queries,
                                                                int k) const {
  return KnnSearch(queries, k, impl_->options.checks);
}

Expected<std::vector<std::vector<Neighbor>>> Matcher::KnnSearch(const cv::Mat& queries, int k,
                                                                int checks) const {
  if (k < 1) return Status::InvalidArgument("Matcher::KnnSearch: k must be >= 1");
  if (checks < 1) return Status::InvalidArgument("Matcher::KnnSearch: checks must be >= 1");
  if (queries.rows == 0 && queries.cols == 0) return std::vector<std::vector<Neighbor>>();
  HELIMAP_RETURN_IF_ERROR(CheckMatrix(queries, impl_->data.type, "Matcher: query descriptors"));
  if (queries.cols != impl_->data.cols()) {
    return Status::InvalidArgument("Matcher: query descriptors have " +
                                   std::to_string(queries.cols) + " columns, the train set " +
                                   std::to_string(impl_->data.cols()));
  }
  return impl_->Knn(queries, k, checks);
}

std::vector<cv::DMatch> FilterNeighbors(const std::vector<std::vector<Neighbor>>& knn,
                                        const MatcherOptions& o,
                                        const std::function<bool(size_t)>& passes_ratio,
                                        MatchStats* stats) {
  MatchStats s;
  s.num_queries = static_cast<int>(knn.size());
  float min_distance = std::numeric_limits<float>::infinity();
  for (const auto& n : knn) {
    if (n.empty()) continue;
    ++s.num_with_neighbor;
    min_distance = std::min(min_distance, n[0].distance);
  }
  s.min_distance = s.num_with_neighbor > 0 ? min_distance : 0.0f;
  const double threshold =
      std::max(o.min_distance_factor * static_cast<double>(s.min_distance), o.min_distance_floor);
  std::vector<cv::DMatch> matches;
  for (size_t q = 0; q < knn.size(); ++q) {
    const auto& n = knn[q];
    if (n.empty()) continue;
    if (o.ratio_test && n.size() >= 2 && !passes_ratio(q)) continue;
    ++s.num_after_ratio;
    if (o.min_distance_factor > 0.0 && !(static_cast<double>(n[0].distance) <= threshold)) {
      continue;
    }
    ++s.num_after_min_distance;
    matches.emplace_back(static_cast<int>(q), n[0].train_index, n[0].distance);
  }
  s.num_after_cross_check = static_cast<int>(matches.size());
  if (stats != nullptr) *stats = s;
  return matches;
}

Expected<std::vector<cv::DMatch>> Matcher::Match(const cv::Mat& queries, MatchStats* stats) const {
  const MatcherOptions& o = impl_->options;
  HELIMAP_ASSIGN_OR_RETURN(auto knn, KnnSearch(queries, o.ratio_test ? 2 : 1));
  MatchStats s;
  std::vector<cv::DMatch> matches = FilterNeighbors(
      knn, o,
      [&](size_t q) {
        return static_cast<double>(knn[q][0].distance) <
               o.ratio * static_cast<double>(knn[q][1].distance);
      },
      &s);
  if (o.cross_check && !matches.empty()) {
    // Nearest query of every matched train row, with an index over the queries.
    MatcherOptions reverse_options = o;
    reverse_options.cross_check = false;
    if (reverse_options.algorithm == MatchAlgorithm::kFlannLsh &&
        reverse_options.lsh_key_bits > queries.cols * 8) {
      reverse_options.lsh_key_bits = queries.cols * 8;
    }
    HELIMAP_ASSIGN_OR_RETURN(Matcher reverse, Build(queries, impl_->data.type, reverse_options));
    std::vector<int> train_rows;
    for (const cv::DMatch& m : matches) train_rows.push_back(m.trainIdx);
    std::sort(train_rows.begin(), train_rows.end());
    train_rows.erase(std::unique(train_rows.begin(), train_rows.end()), train_rows.end());
    cv::Mat subset(static_cast<int>(train_rows.size()), impl_->data.cols(), impl_->data.mat.type());
    for (size_t i = 0; i < train_rows.size(); ++i) {
      impl_->data.mat.row(train_rows[i]).copyTo(subset.row(static_cast<int>(i)));
    }
    HELIMAP_ASSIGN_OR_RETURN(auto back, reverse.KnnSearch(subset, 1));
    std::vector<cv::DMatch> mutual;
    for (const cv::DMatch& m : matches) {
      const size_t i = static_cast<size_t>(
          std::lower_bound(train_rows.begin(), train_rows.end(), m.trainIdx) - train_rows.begin());
      if (!back[i].empty() && back[i][0].train_index == m.queryIdx) mutual.push_back(m);
    }
    matches = std::move(mutual);
  }
  s.num_after_cross_check = static_cast<int>(matches.size());
  if (stats != nullptr) *stats = s;
  return matches;
}

const MatcherOptions& Matcher::options() const { return impl_->options; }
DescriptorType Matcher::descriptor_type() const { return impl_->data.type; }
int Matcher::size() const { return impl_->data.rows(); }

}  // namespace helimap::features
