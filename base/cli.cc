#include "base/cli.h"

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <sstream>

namespace helimap {

ArgParser::ArgParser(std::string command, std::string description)
    : command_(std::move(command)), description_(std::move(description)) {}

void ArgParser::AddPositional(const std::string& name, const std::string& help) {
  positionals_.push_back({name, help, "", true, false});
}

void ArgParser::AddOption(const std::string& name, const std::string& help,
                          const std::string& default_value, bool required) {
  options_.push_back({name, help, default_value, required, false});
  values_[name] = default_value;
}

void ArgParser::AddFlag(const std::string& name, const std::string& help) {
  options_.push_back({name, help, "", false, true});
}

Status ArgParser::Parse(int argc, const char* const* argv, int first) {
  size_t next_positional = 0;
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      help_requested_ = true;
      return Status::Ok();
    }
    if (arg.rfind("--", 0) == 0) {
      std::string name = arg.substr(2);
      std::string value;
      bool has_inline = false;
      if (const size_t eq = name.find('='); eq != std::string::npos) {
        value = name.substr(eq + 1);
        name = name.substr(0, eq);
        has_inline = true;
      }
      const Spec* spec = nullptr;
      for (const Spec& s : options_) {
        if (s.name == name) spec = &s;
      }
      if (spec == nullptr) {
        return Status::InvalidArgument("unknown option --" + name + " (see " + command_ +
                                       " --help)");
      }
      if (spec->is_flag) {
        given_[name] = true;
        continue;
      }
      if (!has_inline) {
        if (i + 1 >= argc) return Status::InvalidArgument("option --" + name + " needs a value");
        value = argv[++i];
      }
      values_[name] = value;
      given_[name] = true;
      continue;
    }
    if (next_positional >= positionals_.size()) {
      return Status::InvalidArgument("unexpected argument '" + arg + "' (see " + command_ +
                                     " --help)");
    }
    values_[positionals_[next_positional].name] = arg;
    given_[positionals_[next_positional].name] = true;
    ++next_positional;
  }
  if (next_positional < positionals_.size()) {
    return Status::InvalidArgument("missing argument " + positionals_[next_positional].name +
                                   " (see " + command_ + " --help)");
  }
  for (const Spec& s : options_) {
    if (s.required && !Has(s.name)) {
      return Status::InvalidArgument("missing required option --" + s.name + " (see " + command_ +
                                     " --help)");
    }
  }
  return Status::Ok();
}

std::string ArgParser::Help() const {
  std::ostringstream out;
  out << "usage: " << command_;
  for (const Spec& p : positionals_) out << " " << p.name;
  if (!options_.empty()) out << " [options]";
  out << "\n\n" << description_ << "\n";
  if (!positionals_.empty()) {
    out << "\narguments:\n";
    for (const Spec& p : positionals_) out << "  " << p.name << "\n      " << p.help << "\n";
  }
  if (!options_.empty()) {
    out << "\noptions:\n";
    for (const Spec& s : options_) {
      out << "  --" << s.name << (s.is_flag ? "" : " VALUE");
      if (s.required) out << "  (required)";
      out << "\n      " << s.help;
      if (!s.is_flag && !s.default_value.empty()) out << " [default: " << s.default_value << "]";
      out << "\n";
    }
  }
  out << "  --help\n      print this help\n";
  return out.str();
}

const std::string& ArgParser::Get(const std::string& name) const {
  static const std::string kEmpty;
  const auto it = values_.find(name);
  return it == values_.end() ? kEmpty : it->second;
}

bool ArgParser::Has(const std::string& name) const { return given_.count(name) > 0; }

bool ArgParser::Flag(const std::string& name) const { return Has(name); }

Expected<double> ArgParser::GetDouble(const std::string& name) const {
  const std::string& v = Get(name);
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (v.empty() || end == nullptr || *end != '\0') {
    return Status::InvalidArgument("--" + name + ": '" + v + "' is not a number");
  }
  return d;
}

Expected<long long> ArgParser::GetInt(const std::string& name) const {
  const std::string& v = Get(name);
  char* end = nullptr;
  const long long i = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || end == nullptr || *end != '\0') {
    return Status::InvalidArgument("--" + name + ": '" + v + "' is not an integer");
  }
  return i;
}

Expected<std::vector<double>> ArgParser::GetDoubles(const std::string& name) const {
  std::vector<double> out;
  std::stringstream ss(Get(name));
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double d = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0') {
      return Status::InvalidArgument("--" + name + ": '" + item + "' is not a number");
    }
    out.push_back(d);
  }
  return out;
}

int ExitWithError(const std::string& program, const Status& status) {
  std::fprintf(stderr, "%s: %s\n", program.c_str(), status.message().c_str());
  return status.code() == StatusCode::kInvalidArgument ? 2 : 1;
}

int RunCli(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: internal error: %s\n", program.c_str(), e.what());
  } catch (...) {
    std::fprintf(stderr, "%s: internal error (unknown exception)\n", program.c_str());
  }
  return 1;
}

}  // namespace helimap
