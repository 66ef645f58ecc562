// Status and Expected<T>: how expected failures travel.
//
// A corrupt package, an unreadable image, COLMAP exiting non-zero or an image set with no overlap
// are not exceptions but values: functions return a Status (success or an error with a message that
// tells the user what to do) or an Expected<T> (a T or such an error). Programmer errors (violated
// preconditions) may assert instead. The CLI layer turns an error into one line on stderr and a
// non-zero exit code.
#pragma once

#include <cassert>
#include <optional>
#include <string>
#include <utility>

namespace helimap {

// What kind of failure a Status reports; lets callers react without parsing messages.
enum class StatusCode {
  kOk = 0,
  kInvalidArgument,     // The caller passed nonsense (an option out of range, a bad path).
  kNotFound,            // A file, image, tile or id does not exist.
  kIoError,             // The operating system failed a read, write, rename or mmap.
  kCorruption,          // A file exists but its bytes are not what the format promises.
  kUnsupported,         // A valid request this build or format version cannot serve.
  kFailedPrecondition,  // The state of the world prevents the step (too few images, no overlap).
  kExternalError,       // An external program (COLMAP, ffmpeg) failed.
  kInternal,            // A bug: an invariant did not hold.
};

// Returns a short name of the code, e.g. "Corruption".
const char* StatusCodeName(StatusCode code);

// The outcome of an operation: OK, or a code and a message naming the file and the problem.
// Cheap to copy when OK. Thread-compatible.
class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return Status(); }
  static Status InvalidArgument(std::string m) {
    return {StatusCode::kInvalidArgument, std::move(m)};
  }
  static Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
  static Status IoError(std::string m) { return {StatusCode::kIoError, std::move(m)}; }
  static Status Corruption(std::string m) { return {StatusCode::kCorruption, std::move(m)}; }
  static Status Unsupported(std::string m) { return {StatusCode::kUnsupported, std::move(m)}; }
  static Status FailedPrecondition(std::string m) {
    return {StatusCode::kFailedPrecondition, std::move(m)};
  }
  static Status ExternalError(std::string m) { return {StatusCode::kExternalError, std::move(m)}; }
  static Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

  // "Corruption: package.hmp: section 'landmarks' checksum mismatch", or "OK".
  std::string ToString() const;

  // Returns a copy whose message is prefixed with `context` and ": ".
  Status WithContext(const std::string& context) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

// Either a value of type T or a non-OK Status. Modeled on std::expected (C++23).
template <typename T>
class [[nodiscard]] Expected {
 public:
  Expected(T value) : value_(std::move(value)) {}         // NOLINT(google-explicit-constructor)
  Expected(Status status) : status_(std::move(status)) {  // NOLINT(google-explicit-constructor)
    assert(!status_.ok() && "Expected<T> built from an OK Status has no value");
    if (status_.ok()) status_ = Status::Internal("Expected built from OK status without value");
  }

  bool ok() const { return value_.has_value(); }
  explicit operator bool() const { return ok(); }
  // The error; OK when a value is held.
  const Status& status() const { return status_; }

  T& value() & {
    assert(ok());
    return *value_;
  }
  const T& value() const& {
    assert(ok());
    return *value_;
  }
  T&& value() && {
    assert(ok());
    return std::move(*value_);
  }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::optional<T> value_;
  Status status_;
};

}  // namespace helimap

// Returns from the enclosing function when `expr` (a Status) is not OK.
#define HELIMAP_RETURN_IF_ERROR(expr)                  \
  do {                                                 \
    ::helimap::Status _helimap_status = (expr);        \
    if (!_helimap_status.ok()) return _helimap_status; \
  } while (0)

#define HELIMAP_CONCAT_INNER(a, b) a##b
#define HELIMAP_CONCAT(a, b) HELIMAP_CONCAT_INNER(a, b)

// `HELIMAP_ASSIGN_OR_RETURN(auto x, Foo());` declares x from Foo()'s value or returns its error.
#define HELIMAP_ASSIGN_OR_RETURN(lhs, expr) \
  HELIMAP_ASSIGN_OR_RETURN_IMPL(HELIMAP_CONCAT(_helimap_expected_, __LINE__), lhs, expr)
#define HELIMAP_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                  \
  if (!tmp.ok()) return tmp.status();                 \
  lhs = std::move(tmp).value()
