#include <pliant/stream/udp_socket.hpp>

#include <pliant/common/errors.hpp>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>
#include <stdexcept>

namespace pliant {

std::string Endpoint::to_string() const {
  return detail::concat((address >> 24) & 0xFF, '.', (address >> 16) & 0xFF, '.', (address >> 8) & 0xFF, '.',
                        address & 0xFF, ':', port);
}

std::uint32_t parse_ipv4(const std::string& text, const char* what) {
  in_addr a{};
  if (inet_pton(AF_INET, text.c_str(), &a) != 1)
    throw_invalid(what, ": expected a dotted-quad IPv4 address such as 127.0.0.1, got '", text, "'");
  return ntohl(a.s_addr);
}

UdpSocket::~UdpSocket() { close(); }

void UdpSocket::open(std::uint32_t address, std::uint16_t port) {
  close();
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(detail::concat("cannot create a UDP socket: ", std::strerror(errno)));
  const int one = 1;
  // kernel receive timestamps make the latency figures include our own wake-up delay
  ::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_addr.s_addr = htonl(address);
  sa.sin_port = htons(port);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0) {
    const int err = errno;
    ::close(fd);
    throw std::runtime_error(detail::concat("cannot bind UDP ", Endpoint{address, port}.to_string(), ": ",
                                            std::strerror(err)));
  }
  socklen_t len = sizeof sa;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&sa), &len);
  fd_ = fd;
  local_port_ = ntohs(sa.sin_port);
}

void UdpSocket::close() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  local_port_ = 0;
}

bool UdpSocket::wait_readable(double timeout) noexcept {
  if (fd_ < 0) return false;
  const std::int64_t deadline = steady_ns() + static_cast<std::int64_t>(timeout * 1e9);
  for (;;) {
    pollfd p{fd_, POLLIN, 0};
    const std::int64_t left_ns = deadline - steady_ns();
    const int ms = left_ns <= 0 ? 0 : static_cast<int>((left_ns + 999999) / 1000000);
    const int r = ::poll(&p, 1, ms);
    if (r > 0) return (p.revents & POLLIN) != 0;
    if (r == 0) return false;
    if (errno != EINTR) {
      last_error_ = errno;
      return false;
    }
  }
}

bool UdpSocket::receive(std::uint8_t* buffer, std::size_t capacity, Datagram& out) noexcept {
  if (fd_ < 0) return false;
  sockaddr_in src{};
  iovec iov{buffer, capacity};
  alignas(cmsghdr) unsigned char control[CMSG_SPACE(sizeof(timespec))];
  msghdr msg{};
  msg.msg_name = &src;
  msg.msg_namelen = sizeof src;
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  ssize_t n;
  do {
    n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
  } while (n < 0 && errno == EINTR);
  if (n < 0) {
    last_error_ = errno;
    return false;
  }
  out.size = static_cast<std::size_t>(n) < capacity ? static_cast<std::size_t>(n) : capacity;
  out.truncated = (msg.msg_flags & MSG_TRUNC) != 0;
  out.source.address = ntohl(src.sin_addr.s_addr);
  out.source.port = ntohs(src.sin_port);
  out.rx_realtime_ns = 0;
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
      timespec ts;
      std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
      out.rx_realtime_ns = static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
    }
  }
  if (out.rx_realtime_ns == 0) out.rx_realtime_ns = realtime_ns();
  return true;
}

bool UdpSocket::send_to(const std::uint8_t* data, std::size_t size, const Endpoint& destination) noexcept {
  if (fd_ < 0) return false;
  sockaddr_in dst{};
  dst.sin_family = AF_INET;
  dst.sin_addr.s_addr = htonl(destination.address);
  dst.sin_port = htons(destination.port);
  ssize_t n;
  do {
    n = ::sendto(fd_, data, size, 0, reinterpret_cast<sockaddr*>(&dst), sizeof dst);
  } while (n < 0 && errno == EINTR);
  if (n < 0 || static_cast<std::size_t>(n) != size) {
    last_error_ = n < 0 ? errno : EMSGSIZE;
    return false;
  }
  return true;
}

std::int64_t steady_ns() noexcept {
  timespec ts;
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

std::int64_t realtime_ns() noexcept {
  timespec ts;
  ::clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

double thread_cpu_seconds() noexcept {
  timespec ts;
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace pliant
