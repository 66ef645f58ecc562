// A small flag parser shared by every CLI, so that all of them take `--name value`, `--flag`,
// positional arguments and `--help` the same way, and fail the same way: one line on stderr and a
// non-zero exit code.
//
//   ArgParser args("featuredb info", "Prints counts, extent, ... of a package.");
//   args.AddPositional("PKG", "the package file");
//   args.AddFlag("json", "print JSON instead of text");
//   args.AddOption("format", "json|ply|colmap-text", "json");
//   if (auto s = args.Parse(argc, argv); !s.ok()) return ExitWithError(s);
//   if (args.help_requested()) { std::cout << args.Help(); return 0; }
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {

class ArgParser {
 public:
  ArgParser(std::string command, std::string description);

  // A required positional argument, in order.
  void AddPositional(const std::string& name, const std::string& help);
  // `--name VALUE`. An empty default with required=true makes it mandatory.
  void AddOption(const std::string& name, const std::string& help,
                 const std::string& default_value = "", bool required = false);
  // `--name`, a boolean switch.
  void AddFlag(const std::string& name, const std::string& help);

  // Parses argv[first..argc). Unknown options, missing values and missing required arguments are
  // InvalidArgument errors naming the argument. `--help`/`-h` sets help_requested() and succeeds.
  Status Parse(int argc, const char* const* argv, int first = 1);

  bool help_requested() const { return help_requested_; }
  std::string Help() const;

  const std::string& Get(const std::string& name) const;  // Option or positional value.
  bool Has(const std::string& name) const;                // Given on the command line.
  bool Flag(const std::string& name) const;
  Expected<double> GetDouble(const std::string& name) const;
  Expected<long long> GetInt(const std::string& name) const;
  // Comma-separated numbers, e.g. "--prior 1.5,2,3".
  Expected<std::vector<double>> GetDoubles(const std::string& name) const;

 private:
  struct Spec {
    std::string name, help, default_value;
    bool required = false;
    bool is_flag = false;
  };
  std::string command_, description_;
  std::vector<Spec> positionals_;
  std::vector<Spec> options_;
  std::map<std::string, std::string> values_;
  std::map<std::string, bool> given_;
  bool help_requested_ = false;
};

// Prints "<program>: <message>" to stderr and returns the exit code for it (1, or 2 for
// InvalidArgument).
int ExitWithError(const std::string& program, const Status& status);

// Runs `body`, turning any escaped exception into one line on stderr and exit code 1.
int RunCli(const std::string& program, const std::function<int()>& body);

}  // namespace helimap
