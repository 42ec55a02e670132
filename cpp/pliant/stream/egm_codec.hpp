#pragma once
/// @file
/// Allocation-free EGM codec, wire-identical to protobuf for egm.proto.
///
/// Encoding writes known fields in field-number order, repeated doubles unpacked (proto2's
/// default), exactly as libprotobuf serializes. Decoding accepts what protobuf's
/// ParsePartialFromArray accepts: fields in any order or repeated (last scalar wins, nested
/// messages merge, lists append), missing fields, unknown fields of every wire type (skipped,
/// groups included), known fields with an unexpected wire type (skipped as unknown, as protobuf
/// does), packed and unpacked repeated doubles, and out-of-range enum values (treated as absent,
/// proto2's closed enums). Malformed or truncated input gives a status; nothing throws,
/// allocates or reads outside [data, data + size).

#include <pliant/stream/egm_messages.hpp>

#include <cstddef>
#include <cstdint>

namespace pliant::egm {

/// Outcome of a decode.
enum class DecodeStatus : std::uint8_t {
  OK = 0,
  TRUNCATED,        ///< input ends inside a field
  BAD_VARINT,       ///< varint longer than 10 bytes (5 for tags and lengths, as protobuf)
  BAD_WIRE_TYPE,    ///< wire type 6 or 7, or an end-group without its start
  BAD_FIELD,        ///< field number 0
  BAD_LENGTH,       ///< length prefix past the end, or packed doubles not a multiple of 8 bytes
  TOO_MANY_VALUES,  ///< a repeated field holds more values than our capacity
  TOO_DEEP,         ///< unknown groups nested deeper than 32 levels
};

/// Short upper-case name of a status, e.g. "TRUNCATED".
const char* to_string(DecodeStatus status) noexcept;

/// Decode an EgmRobot (controller -> sensor) from size bytes at data into out (reset first).
DecodeStatus decode(const std::uint8_t* data, std::size_t size, EgmRobot& out) noexcept;
/// Decode an EgmSensor (sensor -> controller) from size bytes at data into out (reset first).
DecodeStatus decode(const std::uint8_t* data, std::size_t size, EgmSensor& out) noexcept;

/// Encoded size of a message in bytes.
std::size_t encoded_size(const EgmRobot& msg) noexcept;
std::size_t encoded_size(const EgmSensor& msg) noexcept;

/// Encode msg into [buffer, buffer + capacity). Returns the number of bytes written, or 0 when
/// the buffer is too small (then the buffer content is unspecified).
std::size_t encode(const EgmRobot& msg, std::uint8_t* buffer, std::size_t capacity) noexcept;
std::size_t encode(const EgmSensor& msg, std::uint8_t* buffer, std::size_t capacity) noexcept;

/// Largest datagram the EGM endpoints of pliant send or accept (bytes). abb_libegm receives into
/// 1024 bytes; a full EgmRobot with every field at capacity stays below this bound.
inline constexpr std::size_t kMaxDatagram = 2048;

}  // namespace pliant::egm
