#include <pliant/stream/egm_codec.hpp>

#include <cstring>

namespace pliant::egm {
namespace {

// protobuf wire types
constexpr std::uint32_t VARINT = 0, FIXED64 = 1, LEN = 2, SGROUP = 3, EGROUP = 4, FIXED32 = 5;
constexpr int kMaxGroupDepth = 32;

#define PLIANT_EGM_TRY(expr)                   \
  do {                                         \
    const DecodeStatus st_ = (expr);           \
    if (st_ != DecodeStatus::OK) return st_;   \
  } while (0)

// ---------------------------------------------------------------------------------------------
// decoding

struct Reader {
  const std::uint8_t* p;
  const std::uint8_t* end;
  std::size_t left() const { return static_cast<std::size_t>(end - p); }
};

DecodeStatus read_varint(Reader& r, std::uint64_t& v) {
  std::uint64_t result = 0;
  for (int i = 0; i < 10; ++i) {
    if (r.p == r.end) return DecodeStatus::TRUNCATED;
    const std::uint8_t b = *r.p++;
    result |= static_cast<std::uint64_t>(b & 0x7F) << (7 * i);
    if ((b & 0x80) == 0) {
      v = result;
      return DecodeStatus::OK;
    }
  }
  return DecodeStatus::BAD_VARINT;
}

// Tags and lengths: protobuf reads at most 5 bytes for them and keeps the low 32 bits.
DecodeStatus read_varint32(Reader& r, std::uint64_t& v) {
  std::uint64_t result = 0;
  for (int i = 0; i < 5; ++i) {
    if (r.p == r.end) return DecodeStatus::TRUNCATED;
    const std::uint8_t b = *r.p++;
    result |= static_cast<std::uint64_t>(b & 0x7F) << (7 * i);
    if ((b & 0x80) == 0) {
      v = result & 0xFFFFFFFFull;
      return DecodeStatus::OK;
    }
  }
  return DecodeStatus::BAD_VARINT;
}

DecodeStatus read_fixed64(Reader& r, std::uint64_t& bits) {
  if (r.left() < 8) return DecodeStatus::TRUNCATED;
  bits = 0;
  for (int i = 0; i < 8; ++i) bits |= static_cast<std::uint64_t>(r.p[i]) << (8 * i);
  r.p += 8;
  return DecodeStatus::OK;
}

double bits_to_double(std::uint64_t bits) {
  double d;
  std::memcpy(&d, &bits, sizeof d);
  return d;
}

DecodeStatus read_double(Reader& r, double& v) {
  std::uint64_t bits;
  PLIANT_EGM_TRY(read_fixed64(r, bits));
  v = bits_to_double(bits);
  return DecodeStatus::OK;
}

// A length-delimited payload as its own reader.
DecodeStatus read_length_delimited(Reader& r, Reader& sub) {
  std::uint64_t len;
  PLIANT_EGM_TRY(read_varint32(r, len));
  if (len > r.left()) return DecodeStatus::TRUNCATED;
  sub.p = r.p;
  sub.end = r.p + len;
  r.p += len;
  return DecodeStatus::OK;
}

DecodeStatus read_key(Reader& r, std::uint32_t& field, std::uint32_t& wire_type) {
  std::uint64_t key;
  PLIANT_EGM_TRY(read_varint32(r, key));
  field = static_cast<std::uint32_t>(key >> 3);
  wire_type = static_cast<std::uint32_t>(key & 7);
  if (field == 0) return DecodeStatus::BAD_FIELD;
  if (wire_type > FIXED32) return DecodeStatus::BAD_WIRE_TYPE;
  return DecodeStatus::OK;
}

DecodeStatus skip_field(Reader& r, std::uint32_t field, std::uint32_t wire_type, int depth) {
  switch (wire_type) {
    case VARINT: {
      std::uint64_t v;
      return read_varint(r, v);
    }
    case FIXED64:
      if (r.left() < 8) return DecodeStatus::TRUNCATED;
      r.p += 8;
      return DecodeStatus::OK;
    case LEN: {
      Reader sub;
      return read_length_delimited(r, sub);
    }
    case FIXED32:
      if (r.left() < 4) return DecodeStatus::TRUNCATED;
      r.p += 4;
      return DecodeStatus::OK;
    case SGROUP: {
      if (depth >= kMaxGroupDepth) return DecodeStatus::TOO_DEEP;
      for (;;) {
        if (r.p == r.end) return DecodeStatus::TRUNCATED;
        std::uint32_t f, wt;
        PLIANT_EGM_TRY(read_key(r, f, wt));
        if (wt == EGROUP) return f == field ? DecodeStatus::OK : DecodeStatus::BAD_WIRE_TYPE;
        PLIANT_EGM_TRY(skip_field(r, f, wt, depth + 1));
      }
    }
    default:  // an end-group outside its group
      return DecodeStatus::BAD_WIRE_TYPE;
  }
}

// Calls on_field(reader, field, wire_type, handled) for every field; fields it leaves unhandled
// (unknown ones, or known ones with an unexpected wire type) are skipped.
template <typename OnField>
DecodeStatus for_each_field(Reader r, OnField&& on_field) {
  while (r.p < r.end) {
    std::uint32_t field, wt;
    PLIANT_EGM_TRY(read_key(r, field, wt));
    if (wt == EGROUP) return DecodeStatus::BAD_WIRE_TYPE;
    bool handled = false;
    PLIANT_EGM_TRY(on_field(r, field, wt, handled));
    if (!handled) PLIANT_EGM_TRY(skip_field(r, field, wt, 0));
  }
  return DecodeStatus::OK;
}

// Field decoders: each checks the wire type and leaves `handled` false on a mismatch, so the
// field is skipped as unknown, which is what protobuf does.
DecodeStatus field_varint(Reader& r, std::uint32_t wt, bool& handled, std::uint64_t& v) {
  if (wt != VARINT) return DecodeStatus::OK;
  handled = true;
  return read_varint(r, v);
}

DecodeStatus field_u32(Reader& r, std::uint32_t wt, bool& handled, bool& has, std::uint32_t& out) {
  std::uint64_t v = 0;
  PLIANT_EGM_TRY(field_varint(r, wt, handled, v));
  if (handled) {
    has = true;
    out = static_cast<std::uint32_t>(v);
  }
  return DecodeStatus::OK;
}

DecodeStatus field_u64(Reader& r, std::uint32_t wt, bool& handled, bool& has, std::uint64_t& out) {
  std::uint64_t v = 0;
  PLIANT_EGM_TRY(field_varint(r, wt, handled, v));
  if (handled) {
    has = true;
    out = v;
  }
  return DecodeStatus::OK;
}

DecodeStatus field_bool(Reader& r, std::uint32_t wt, bool& handled, bool& has, bool& out) {
  std::uint64_t v = 0;
  PLIANT_EGM_TRY(field_varint(r, wt, handled, v));
  if (handled) {
    has = true;
    out = v != 0;
  }
  return DecodeStatus::OK;
}

// proto2 enums are closed: a value outside the enum leaves the field absent.
template <typename E>
DecodeStatus field_enum(Reader& r, std::uint32_t wt, bool& handled, bool& has, E& out,
                        std::int32_t max_value) {
  std::uint64_t v = 0;
  PLIANT_EGM_TRY(field_varint(r, wt, handled, v));
  if (handled) {
    const auto value = static_cast<std::int32_t>(static_cast<std::uint32_t>(v));
    if (value >= 0 && value <= max_value) {
      has = true;
      out = static_cast<E>(value);
    }
  }
  return DecodeStatus::OK;
}

DecodeStatus field_double(Reader& r, std::uint32_t wt, bool& handled, bool& has, double& out) {
  if (wt != FIXED64) return DecodeStatus::OK;
  handled = true;
  has = true;
  return read_double(r, out);
}

// A repeated double: one value (unpacked, wire type 1) or a packed run (wire type 2).
template <int N>
DecodeStatus field_doubles(Reader& r, std::uint32_t wt, bool& handled, DoubleList<N>& list) {
  if (wt == FIXED64) {
    handled = true;
    double v;
    PLIANT_EGM_TRY(read_double(r, v));
    return list.push(v) ? DecodeStatus::OK : DecodeStatus::TOO_MANY_VALUES;
  }
  if (wt == LEN) {
    handled = true;
    Reader sub;
    PLIANT_EGM_TRY(read_length_delimited(r, sub));
    if (sub.left() % 8 != 0) return DecodeStatus::BAD_LENGTH;
    while (sub.p < sub.end) {
      double v;
      PLIANT_EGM_TRY(read_double(sub, v));
      if (!list.push(v)) return DecodeStatus::TOO_MANY_VALUES;
    }
  }
  return DecodeStatus::OK;
}

// Nested messages: parse the payload into `out`, merging with what is there.
template <typename M>
DecodeStatus parse(Reader r, M& out);

template <typename M>
DecodeStatus field_message(Reader& r, std::uint32_t wt, bool& handled, bool& has, M& out) {
  if (wt != LEN) return DecodeStatus::OK;
  handled = true;
  has = true;
  Reader sub;
  PLIANT_EGM_TRY(read_length_delimited(r, sub));
  return parse(sub, out);
}

template <>
DecodeStatus parse(Reader r, EgmHeader& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_u32(r, wt, h, m.has_seqno, m.seqno);
      case 2: return field_u32(r, wt, h, m.has_tm, m.tm);
      case 3: return field_enum(r, wt, h, m.has_mtype, m.mtype, 4);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmCartesian& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_double(r, wt, h, m.has_x, m.x);
      case 2: return field_double(r, wt, h, m.has_y, m.y);
      case 3: return field_double(r, wt, h, m.has_z, m.z);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmQuaternion& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_double(r, wt, h, m.has_u0, m.u0);
      case 2: return field_double(r, wt, h, m.has_u1, m.u1);
      case 3: return field_double(r, wt, h, m.has_u2, m.u2);
      case 4: return field_double(r, wt, h, m.has_u3, m.u3);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmEuler& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_double(r, wt, h, m.has_x, m.x);
      case 2: return field_double(r, wt, h, m.has_y, m.y);
      case 3: return field_double(r, wt, h, m.has_z, m.z);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmClock& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_u64(r, wt, h, m.has_sec, m.sec);
      case 2: return field_u64(r, wt, h, m.has_usec, m.usec);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmTimestamp& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_u64(r, wt, h, m.has_sec, m.sec);
      case 2: return field_u64(r, wt, h, m.has_nsec, m.nsec);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmPose& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_message(r, wt, h, m.has_pos, m.pos);
      case 2: return field_message(r, wt, h, m.has_orient, m.orient);
      case 3: return field_message(r, wt, h, m.has_euler, m.euler);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmCartesianSpeed& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_doubles(r, wt, h, m.value) : DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmJoints& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_doubles(r, wt, h, m.joints) : DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmJointSpace& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_message(r, wt, h, m.has_joints, m.joints);
      case 2: return field_message(r, wt, h, m.has_cartesian, m.cartesian);
      case 3: return field_message(r, wt, h, m.has_external_joints, m.external_joints);
      case 4: return field_message(r, wt, h, m.has_time, m.time);
      case 5: return field_message(r, wt, h, m.has_time_stamp, m.time_stamp);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmSpeedRef& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_message(r, wt, h, m.has_joints, m.joints);
      case 2: return field_message(r, wt, h, m.has_cartesians, m.cartesians);
      case 3: return field_message(r, wt, h, m.has_external_joints, m.external_joints);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmMotorState& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_enum(r, wt, h, m.has_state, m.state, 2) : DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmMciState& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_enum(r, wt, h, m.has_state, m.state, 3) : DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmRapidCtrlExecState& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_enum(r, wt, h, m.has_state, m.state, 2) : DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmTestSignals& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    return f == 1 ? field_doubles(r, wt, h, m.signals) : DecodeStatus::OK;
  });
}

// Both layouts: field 1 doubles (RobotWare 6 force) or a varint (RobotWare 7 fcActive);
// field 2 doubles (RobotWare 7 force).
template <>
DecodeStatus parse(Reader r, EgmMeasuredForce& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    if (f == 1 && wt == VARINT) return field_bool(r, wt, h, m.has_fc_active, m.fc_active);
    if (f == 1) return field_doubles(r, wt, h, m.force);
    if (f == 2 && wt == LEN) {
      // unknown to egm.proto: accept exactly what protobuf would skip, read it when it is doubles
      Reader peek = r, sub;
      PLIANT_EGM_TRY(read_length_delimited(peek, sub));
      if (sub.left() % 8 != 0) return DecodeStatus::OK;
    }
    if (f == 2) return field_doubles(r, wt, h, m.force);
    return DecodeStatus::OK;
  });
}

template <>
DecodeStatus parse(Reader r, EgmCollisionInfo& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_bool(r, wt, h, m.has_collsion_triggered, m.collsion_triggered);
      case 2: return field_doubles(r, wt, h, m.coll_det_quota);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmRapidData& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_bool(r, wt, h, m.has_dig_val, m.dig_val);
      case 2: return field_doubles(r, wt, h, m.dnum);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmRobot& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_message(r, wt, h, m.has_header, m.header);
      case 2: return field_message(r, wt, h, m.has_feed_back, m.feed_back);
      case 3: return field_message(r, wt, h, m.has_planned, m.planned);
      case 4: return field_message(r, wt, h, m.has_motor_state, m.motor_state);
      case 5: return field_message(r, wt, h, m.has_mci_state, m.mci_state);
      case 6: return field_bool(r, wt, h, m.has_mci_convergence_met, m.mci_convergence_met);
      case 7: return field_message(r, wt, h, m.has_test_signals, m.test_signals);
      case 8: return field_message(r, wt, h, m.has_rapid_exec_state, m.rapid_exec_state);
      case 9: return field_message(r, wt, h, m.has_measured_force, m.measured_force);
      case 10: return field_double(r, wt, h, m.has_utilization_rate, m.utilization_rate);
      case 11: return field_u32(r, wt, h, m.has_move_index, m.move_index);
      case 12: return field_message(r, wt, h, m.has_collision_info, m.collision_info);
      case 13: return field_message(r, wt, h, m.has_rapid_from_robot, m.rapid_from_robot);
      case 14: return field_message(r, wt, h, m.has_torque_ref, m.torque_ref);
      default: return DecodeStatus::OK;
    }
  });
}

template <>
DecodeStatus parse(Reader r, EgmSensor& m) {
  return for_each_field(r, [&](Reader& r, std::uint32_t f, std::uint32_t wt, bool& h) {
    switch (f) {
      case 1: return field_message(r, wt, h, m.has_header, m.header);
      case 2: return field_message(r, wt, h, m.has_planned, m.planned);
      case 3: return field_message(r, wt, h, m.has_speed_ref, m.speed_ref);
      case 4: return field_message(r, wt, h, m.has_rapid_to_robot, m.rapid_to_robot);
      default: return DecodeStatus::OK;
    }
  });
}

// ---------------------------------------------------------------------------------------------
// encoding: every emit() runs twice for a nested message, once into a SizeSink for the length
// prefix and once into the real sink; the messages are small and shallow, so this costs less
// than caching sizes.

struct SizeSink {
  std::size_t n = 0;
  void byte(std::uint8_t) { ++n; }
};

struct BufferSink {
  std::uint8_t* p;
  std::uint8_t* end;
  bool overflow = false;
  void byte(std::uint8_t b) {
    if (p < end)
      *p++ = b;
    else
      overflow = true;
  }
};

template <typename S>
void put_varint(S& s, std::uint64_t v) {
  while (v >= 0x80) {
    s.byte(static_cast<std::uint8_t>(v | 0x80));
    v >>= 7;
  }
  s.byte(static_cast<std::uint8_t>(v));
}

template <typename S>
void put_key(S& s, std::uint32_t field, std::uint32_t wire_type) {
  put_varint(s, (static_cast<std::uint64_t>(field) << 3) | wire_type);
}

template <typename S>
void put_double(S& s, std::uint32_t field, double v) {
  put_key(s, field, FIXED64);
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  for (int i = 0; i < 8; ++i) s.byte(static_cast<std::uint8_t>(bits >> (8 * i)));
}

template <typename S>
void put_uint(S& s, std::uint32_t field, std::uint64_t v) {
  put_key(s, field, VARINT);
  put_varint(s, v);
}

template <typename S, int N>
void put_doubles(S& s, std::uint32_t field, const DoubleList<N>& list) {
  for (int i = 0; i < list.count; ++i) put_double(s, field, list.values[i]);
}

template <typename S, typename M>
void put_message(S& s, std::uint32_t field, const M& m);

template <typename S>
void emit(S& s, const EgmHeader& m) {
  if (m.has_seqno) put_uint(s, 1, m.seqno);
  if (m.has_tm) put_uint(s, 2, m.tm);
  if (m.has_mtype) put_uint(s, 3, static_cast<std::uint32_t>(m.mtype));
}

template <typename S>
void emit(S& s, const EgmCartesian& m) {
  if (m.has_x) put_double(s, 1, m.x);
  if (m.has_y) put_double(s, 2, m.y);
  if (m.has_z) put_double(s, 3, m.z);
}

template <typename S>
void emit(S& s, const EgmQuaternion& m) {
  if (m.has_u0) put_double(s, 1, m.u0);
  if (m.has_u1) put_double(s, 2, m.u1);
  if (m.has_u2) put_double(s, 3, m.u2);
  if (m.has_u3) put_double(s, 4, m.u3);
}

template <typename S>
void emit(S& s, const EgmEuler& m) {
  if (m.has_x) put_double(s, 1, m.x);
  if (m.has_y) put_double(s, 2, m.y);
  if (m.has_z) put_double(s, 3, m.z);
}

template <typename S>
void emit(S& s, const EgmClock& m) {
  if (m.has_sec) put_uint(s, 1, m.sec);
  if (m.has_usec) put_uint(s, 2, m.usec);
}

template <typename S>
void emit(S& s, const EgmTimestamp& m) {
  if (m.has_sec) put_uint(s, 1, m.sec);
  if (m.has_nsec) put_uint(s, 2, m.nsec);
}

template <typename S>
void emit(S& s, const EgmPose& m) {
  if (m.has_pos) put_message(s, 1, m.pos);
  if (m.has_orient) put_message(s, 2, m.orient);
  if (m.has_euler) put_message(s, 3, m.euler);
}

template <typename S>
void emit(S& s, const EgmCartesianSpeed& m) {
  put_doubles(s, 1, m.value);
}

template <typename S>
void emit(S& s, const EgmJoints& m) {
  put_doubles(s, 1, m.joints);
}

template <typename S>
void emit(S& s, const EgmJointSpace& m) {
  if (m.has_joints) put_message(s, 1, m.joints);
  if (m.has_cartesian) put_message(s, 2, m.cartesian);
  if (m.has_external_joints) put_message(s, 3, m.external_joints);
  if (m.has_time) put_message(s, 4, m.time);
  if (m.has_time_stamp) put_message(s, 5, m.time_stamp);
}

template <typename S>
void emit(S& s, const EgmSpeedRef& m) {
  if (m.has_joints) put_message(s, 1, m.joints);
  if (m.has_cartesians) put_message(s, 2, m.cartesians);
  if (m.has_external_joints) put_message(s, 3, m.external_joints);
}

template <typename S>
void emit(S& s, const EgmMotorState& m) {
  if (m.has_state) put_uint(s, 1, static_cast<std::uint32_t>(m.state));
}

template <typename S>
void emit(S& s, const EgmMciState& m) {
  if (m.has_state) put_uint(s, 1, static_cast<std::uint32_t>(m.state));
}

template <typename S>
void emit(S& s, const EgmRapidCtrlExecState& m) {
  if (m.has_state) put_uint(s, 1, static_cast<std::uint32_t>(m.state));
}

template <typename S>
void emit(S& s, const EgmTestSignals& m) {
  put_doubles(s, 1, m.signals);
}

template <typename S>
void emit(S& s, const EgmMeasuredForce& m) {
  put_doubles(s, 1, m.force);  // RobotWare 6 layout, as in egm.proto
}

template <typename S>
void emit(S& s, const EgmCollisionInfo& m) {
  if (m.has_collsion_triggered) put_uint(s, 1, m.collsion_triggered ? 1 : 0);
  put_doubles(s, 2, m.coll_det_quota);
}

template <typename S>
void emit(S& s, const EgmRapidData& m) {
  if (m.has_dig_val) put_uint(s, 1, m.dig_val ? 1 : 0);
  put_doubles(s, 2, m.dnum);
}

template <typename S>
void emit(S& s, const EgmRobot& m) {
  if (m.has_header) put_message(s, 1, m.header);
  if (m.has_feed_back) put_message(s, 2, m.feed_back);
  if (m.has_planned) put_message(s, 3, m.planned);
  if (m.has_motor_state) put_message(s, 4, m.motor_state);
  if (m.has_mci_state) put_message(s, 5, m.mci_state);
  if (m.has_mci_convergence_met) put_uint(s, 6, m.mci_convergence_met ? 1 : 0);
  if (m.has_test_signals) put_message(s, 7, m.test_signals);
  if (m.has_rapid_exec_state) put_message(s, 8, m.rapid_exec_state);
  if (m.has_measured_force) put_message(s, 9, m.measured_force);
  if (m.has_utilization_rate) put_double(s, 10, m.utilization_rate);
  if (m.has_move_index) put_uint(s, 11, m.move_index);
  if (m.has_collision_info) put_message(s, 12, m.collision_info);
  if (m.has_rapid_from_robot) put_message(s, 13, m.rapid_from_robot);
  if (m.has_torque_ref) put_message(s, 14, m.torque_ref);
}

template <typename S>
void emit(S& s, const EgmSensor& m) {
  if (m.has_header) put_message(s, 1, m.header);
  if (m.has_planned) put_message(s, 2, m.planned);
  if (m.has_speed_ref) put_message(s, 3, m.speed_ref);
  if (m.has_rapid_to_robot) put_message(s, 4, m.rapid_to_robot);
}

template <typename S, typename M>
void put_message(S& s, std::uint32_t field, const M& m) {
  SizeSink size;
  emit(size, m);
  put_key(s, field, LEN);
  put_varint(s, size.n);
  emit(s, m);
}

template <typename M>
std::size_t size_of(const M& m) {
  SizeSink s;
  emit(s, m);
  return s.n;
}

template <typename M>
std::size_t encode_into(const M& m, std::uint8_t* buffer, std::size_t capacity) {
  if (buffer == nullptr) return 0;
  BufferSink s{buffer, buffer + capacity};
  emit(s, m);
  if (s.overflow) return 0;
  return static_cast<std::size_t>(s.p - buffer);
}

template <typename M>
DecodeStatus decode_from(const std::uint8_t* data, std::size_t size, M& out) {
  out = M{};
  if (size == 0) return DecodeStatus::OK;  // an empty datagram is an empty message
  if (data == nullptr) return DecodeStatus::TRUNCATED;
  return parse(Reader{data, data + size}, out);
}

#undef PLIANT_EGM_TRY

}  // namespace

const char* to_string(DecodeStatus status) noexcept {
  switch (status) {
    case DecodeStatus::OK: return "OK";
    case DecodeStatus::TRUNCATED: return "TRUNCATED";
    case DecodeStatus::BAD_VARINT: return "BAD_VARINT";
    case DecodeStatus::BAD_WIRE_TYPE: return "BAD_WIRE_TYPE";
    case DecodeStatus::BAD_FIELD: return "BAD_FIELD";
    case DecodeStatus::BAD_LENGTH: return "BAD_LENGTH";
    case DecodeStatus::TOO_MANY_VALUES: return "TOO_MANY_VALUES";
    case DecodeStatus::TOO_DEEP: return "TOO_DEEP";
  }
  return "UNKNOWN";
}

DecodeStatus decode(const std::uint8_t* data, std::size_t size, EgmRobot& out) noexcept {
  return decode_from(data, size, out);
}
DecodeStatus decode(const std::uint8_t* data, std::size_t size, EgmSensor& out) noexcept {
  return decode_from(data, size, out);
}

std::size_t encoded_size(const EgmRobot& msg) noexcept { return size_of(msg); }
std::size_t encoded_size(const EgmSensor& msg) noexcept { return size_of(msg); }

std::size_t encode(const EgmRobot& msg, std::uint8_t* buffer, std::size_t capacity) noexcept {
  return encode_into(msg, buffer, capacity);
}
std::size_t encode(const EgmSensor& msg, std::uint8_t* buffer, std::size_t capacity) noexcept {
  return encode_into(msg, buffer, capacity);
}

}  // namespace pliant::egm
