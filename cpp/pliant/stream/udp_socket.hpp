#pragma once
/// @file
/// A small non-blocking IPv4 UDP socket for the EGM endpoints (POSIX). Opening validates and
/// throws; the per-datagram calls return statuses and neither allocate nor throw.

#include <cstddef>
#include <cstdint>
#include <string>

namespace pliant {

/// An IPv4 address and port in host byte order.
struct Endpoint {
  std::uint32_t address = 0;  ///< host byte order, e.g. 0x7F000001 for 127.0.0.1
  std::uint16_t port = 0;

  bool operator==(const Endpoint& o) const noexcept { return address == o.address && port == o.port; }
  /// Dotted quad and port, "127.0.0.1:6511".
  std::string to_string() const;
};

/// Parse a dotted-quad IPv4 address ("0.0.0.0", "127.0.0.1", "192.168.125.1"; no host names,
/// so nothing blocks on DNS). @throws std::invalid_argument naming what (e.g. "bind_address").
std::uint32_t parse_ipv4(const std::string& text, const char* what);

/// Result of one receive.
struct Datagram {
  std::size_t size = 0;         ///< bytes stored in the buffer
  bool truncated = false;       ///< the datagram was larger than the buffer
  Endpoint source;              ///< sender
  std::int64_t rx_realtime_ns;  ///< kernel receive time (CLOCK_REALTIME), or user time if unavailable
};

class UdpSocket {
 public:
  UdpSocket() = default;
  ~UdpSocket();
  UdpSocket(const UdpSocket&) = delete;
  UdpSocket& operator=(const UdpSocket&) = delete;

  /// Bind to address:port (port 0 = an ephemeral port), non-blocking, with kernel receive
  /// timestamps. @throws std::runtime_error naming the address when binding fails.
  void open(std::uint32_t address, std::uint16_t port);
  void close() noexcept;
  bool is_open() const noexcept { return fd_ >= 0; }
  /// The bound port (host order).
  std::uint16_t local_port() const noexcept { return local_port_; }

  /// Wait until a datagram is readable or timeout seconds pass (retries on EINTR).
  /// Returns true when readable.
  bool wait_readable(double timeout) noexcept;
  /// Read one queued datagram without waiting. Returns false when none is queued (or on error).
  bool receive(std::uint8_t* buffer, std::size_t capacity, Datagram& out) noexcept;
  /// Send size bytes to destination. Returns false on failure (errno kept in last_error()).
  bool send_to(const std::uint8_t* data, std::size_t size, const Endpoint& destination) noexcept;
  /// errno of the last failed call.
  int last_error() const noexcept { return last_error_; }

 private:
  int fd_ = -1;
  std::uint16_t local_port_ = 0;
  int last_error_ = 0;
};

/// Monotonic clock (ns).
std::int64_t steady_ns() noexcept;
/// Wall clock (ns since 1970), the clock of kernel receive timestamps.
std::int64_t realtime_ns() noexcept;
/// CPU time consumed by the calling thread (s).
double thread_cpu_seconds() noexcept;

}  // namespace pliant
