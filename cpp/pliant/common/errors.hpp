#pragma once
/// @file
/// Error tiers: invalid user input throws std::invalid_argument / std::out_of_range (ValueError
/// and IndexError in Python); numerical outcomes are statuses in a Summary, never exceptions.

#include <sstream>
#include <stdexcept>
#include <string>

namespace pliant {

namespace detail {
template <typename... Args>
std::string concat(const Args&... args) {
  std::ostringstream s;
  (s << ... << args);
  return s.str();
}
}  // namespace detail

/// Throw std::invalid_argument built from the streamed arguments.
template <typename... Args>
[[noreturn]] void throw_invalid(const Args&... args) {
  throw std::invalid_argument(detail::concat(args...));
}

/// Throw std::out_of_range built from the streamed arguments.
template <typename... Args>
[[noreturn]] void throw_out_of_range(const Args&... args) {
  throw std::out_of_range(detail::concat(args...));
}

}  // namespace pliant

/// Check a user-facing argument size, naming it in the message.
#define PLIANT_CHECK_SIZE(actual, expected, what)                                              \
  do {                                                                                         \
    if (static_cast<long long>(actual) != static_cast<long long>(expected))                    \
      ::pliant::throw_invalid(what, ": expected size ", static_cast<long long>(expected),      \
                              ", got ", static_cast<long long>(actual));                       \
  } while (0)
