#pragma once
// Errors and checks. Two kinds of failure:
//  - sparsenvs::Error: something the user can cause (a bad file, a missing stage). The message is one
//    sentence naming the file and the problem; the CLI prints it and exits non-zero.
//  - SNV_CHECK*: a broken invariant inside the program. Throws with file, line and the values.
#include <sstream>
#include <stdexcept>
#include <string>

namespace sparsenvs {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

namespace internal {

// Collects a message with operator<< and throws it when destroyed (at the end of the full expression).
class ThrowOnDestroy {
 public:
  ThrowOnDestroy(const char* file, int line, const char* condition) {
    stream_ << file << ":" << line << ": check failed: " << condition << " ";
  }
  ThrowOnDestroy(const ThrowOnDestroy&) = delete;
  ThrowOnDestroy& operator=(const ThrowOnDestroy&) = delete;
  [[noreturn]] ~ThrowOnDestroy() noexcept(false) { throw Error(stream_.str()); }
  template <typename T>
  ThrowOnDestroy& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  std::ostringstream stream_;
};

}  // namespace internal

// The first line of a library's message (LibTorch's and c10d's run over many, with a backtrace),
// so that an error built from it stays one line.
inline std::string FirstLine(const std::string& text) { return text.substr(0, text.find('\n')); }

// Builds a message fluently: throw Error(Msg() << path << ": expected 17 columns, found " << n);
class Msg {
 public:
  template <typename T>
  Msg& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }
  operator std::string() const { return stream_.str(); }  // NOLINT: implicit on purpose

 private:
  std::ostringstream stream_;
};

}  // namespace sparsenvs

#define SNV_CHECK_OP(a, b, op)                                                              \
  if ((a)op(b)) {                                                                                 \
  } else                                                                                          \
    ::sparsenvs::internal::ThrowOnDestroy(__FILE__, __LINE__, #a " " #op " " #b)                  \
        << "(" << (a) << " vs " << (b) << ") "

#define SNV_CHECK(condition) \
  if (condition) {       \
  } else                 \
    ::sparsenvs::internal::ThrowOnDestroy(__FILE__, __LINE__, #condition)
#define SNV_CHECK_EQ(a, b) SNV_CHECK_OP(a, b, ==)
#define SNV_CHECK_NE(a, b) SNV_CHECK_OP(a, b, !=)
#define SNV_CHECK_LT(a, b) SNV_CHECK_OP(a, b, <)
#define SNV_CHECK_LE(a, b) SNV_CHECK_OP(a, b, <=)
#define SNV_CHECK_GT(a, b) SNV_CHECK_OP(a, b, >)
#define SNV_CHECK_GE(a, b) SNV_CHECK_OP(a, b, >=)
