// The hand-written EGM codec against libprotobuf compiled from the same egm.proto: byte identity
// in both directions on random messages, the fact sheet's 77-byte example, and agreement on
// what is accepted for unknown fields, packed lists, truncated and mutated input.

#include "egm.pb.h"

#include <pliant/stream/egm_codec.hpp>
#include <pliant/stream/yumi_joints.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace pb = abb::egm;

namespace pliant::egm {
namespace {

struct Rng {
  std::mt19937_64 engine;
  explicit Rng(std::uint64_t seed) : engine(seed) {}
  bool coin(double p) { return std::uniform_real_distribution<double>(0.0, 1.0)(engine) < p; }
  int below(int n) { return static_cast<int>(engine() % static_cast<std::uint64_t>(n)); }
  // magnitudes from 0 to the full width, so varints of every length appear
  std::uint64_t bits(int max_bits) {
    const int b = below(max_bits + 1);
    return b == 0 ? 0 : engine() >> (64 - b);
  }
  std::uint32_t u32() { return static_cast<std::uint32_t>(bits(32)); }
  double value() {
    switch (below(8)) {
      case 0: return 0.0;
      case 1: return -0.0;
      case 2: return std::numeric_limits<double>::max();
      case 3: return std::numeric_limits<double>::denorm_min();
      default: return std::uniform_real_distribution<double>(-400.0, 400.0)(engine);
    }
  }
};

template <int N>
void fill(Rng& r, DoubleList<N>& o, google::protobuf::RepeatedField<double>* p, int max_count) {
  const int n = r.below(max_count + 1);
  for (int i = 0; i < n; ++i) {
    const double v = r.value();
    o.push(v);
    p->Add(v);
  }
}

void fill(Rng& r, EgmHeader& o, pb::EgmHeader& p) {
  if (r.coin(0.8)) p.set_seqno(o.seqno = r.u32()), o.has_seqno = true;
  if (r.coin(0.8)) p.set_tm(o.tm = r.u32()), o.has_tm = true;
  if (r.coin(0.8)) {
    const int v = r.below(5);
    o.has_mtype = true;
    o.mtype = static_cast<MessageType>(v);
    p.set_mtype(static_cast<pb::EgmHeader_MessageType>(v));
  }
}

// required fields: usually all present, sometimes not (decoding is lenient like ParsePartial)
bool present(Rng& r) { return r.coin(0.95); }

void fill(Rng& r, EgmCartesian& o, pb::EgmCartesian& p) {
  if (present(r)) p.set_x(o.x = r.value()), o.has_x = true;
  if (present(r)) p.set_y(o.y = r.value()), o.has_y = true;
  if (present(r)) p.set_z(o.z = r.value()), o.has_z = true;
}

void fill(Rng& r, EgmQuaternion& o, pb::EgmQuaternion& p) {
  if (present(r)) p.set_u0(o.u0 = r.value()), o.has_u0 = true;
  if (present(r)) p.set_u1(o.u1 = r.value()), o.has_u1 = true;
  if (present(r)) p.set_u2(o.u2 = r.value()), o.has_u2 = true;
  if (present(r)) p.set_u3(o.u3 = r.value()), o.has_u3 = true;
}

void fill(Rng& r, EgmEuler& o, pb::EgmEuler& p) {
  if (present(r)) p.set_x(o.x = r.value()), o.has_x = true;
  if (present(r)) p.set_y(o.y = r.value()), o.has_y = true;
  if (present(r)) p.set_z(o.z = r.value()), o.has_z = true;
}

void fill(Rng& r, EgmClock& o, pb::EgmClock& p) {
  if (present(r)) p.set_sec(o.sec = r.bits(64)), o.has_sec = true;
  if (present(r)) p.set_usec(o.usec = r.bits(64)), o.has_usec = true;
}

void fill(Rng& r, EgmTimestamp& o, pb::EgmTimestamp& p) {
  if (r.coin(0.8)) p.set_sec(o.sec = r.bits(64)), o.has_sec = true;
  if (r.coin(0.8)) p.set_nsec(o.nsec = r.bits(64)), o.has_nsec = true;
}

void fill(Rng& r, EgmPose& o, pb::EgmPose& p) {
  if (r.coin(0.7)) o.has_pos = true, fill(r, o.pos, *p.mutable_pos());
  if (r.coin(0.7)) o.has_orient = true, fill(r, o.orient, *p.mutable_orient());
  if (r.coin(0.7)) o.has_euler = true, fill(r, o.euler, *p.mutable_euler());
}

void fill(Rng& r, EgmJoints& o, pb::EgmJoints& p) { fill(r, o.joints, p.mutable_joints(), 7); }

void fill(Rng& r, EgmJointSpace& o, pb::EgmPlanned& p) {
  if (r.coin(0.8)) o.has_joints = true, fill(r, o.joints, *p.mutable_joints());
  if (r.coin(0.5)) o.has_cartesian = true, fill(r, o.cartesian, *p.mutable_cartesian());
  if (r.coin(0.8)) o.has_external_joints = true, fill(r, o.external_joints, *p.mutable_externaljoints());
  if (r.coin(0.5)) o.has_time = true, fill(r, o.time, *p.mutable_time());
  if (r.coin(0.3)) o.has_time_stamp = true, fill(r, o.time_stamp, *p.mutable_timestamp());
}

void fill(Rng& r, EgmJointSpace& o, pb::EgmFeedBack& p) {
  if (r.coin(0.8)) o.has_joints = true, fill(r, o.joints, *p.mutable_joints());
  if (r.coin(0.5)) o.has_cartesian = true, fill(r, o.cartesian, *p.mutable_cartesian());
  if (r.coin(0.8)) o.has_external_joints = true, fill(r, o.external_joints, *p.mutable_externaljoints());
  if (r.coin(0.5)) o.has_time = true, fill(r, o.time, *p.mutable_time());
  if (r.coin(0.3)) o.has_time_stamp = true, fill(r, o.time_stamp, *p.mutable_timestamp());
}

void fill(Rng& r, EgmRapidData& o, pb::EgmRAPIDdata& p) {
  if (r.coin(0.7)) p.set_digval(o.dig_val = r.coin(0.5)), o.has_dig_val = true;
  fill(r, o.dnum, p.mutable_dnum(), kMaxDnumValues);
}

void fill(Rng& r, EgmRobot& o, pb::EgmRobot& p) {
  if (r.coin(0.9)) o.has_header = true, fill(r, o.header, *p.mutable_header());
  if (r.coin(0.9)) o.has_feed_back = true, fill(r, o.feed_back, *p.mutable_feedback());
  if (r.coin(0.8)) o.has_planned = true, fill(r, o.planned, *p.mutable_planned());
  if (r.coin(0.7)) {
    o.has_motor_state = true;
    pb::EgmMotorState& m = *p.mutable_motorstate();
    if (present(r)) {
      const int v = r.below(3);
      o.motor_state.has_state = true;
      o.motor_state.state = static_cast<MotorState>(v);
      m.set_state(static_cast<pb::EgmMotorState_MotorStateType>(v));
    }
  }
  if (r.coin(0.7)) {
    o.has_mci_state = true;
    pb::EgmMCIState& m = *p.mutable_mcistate();
    if (present(r)) {
      const int v = r.below(4);
      o.mci_state.has_state = true;
      o.mci_state.state = static_cast<MciState>(v);
      m.set_state(static_cast<pb::EgmMCIState_MCIStateType>(v));
    }
  }
  if (r.coin(0.7)) p.set_mciconvergencemet(o.mci_convergence_met = r.coin(0.5)), o.has_mci_convergence_met = true;
  if (r.coin(0.3)) o.has_test_signals = true, fill(r, o.test_signals.signals, p.mutable_testsignals()->mutable_signals(), 12);
  if (r.coin(0.7)) {
    o.has_rapid_exec_state = true;
    pb::EgmRapidCtrlExecState& m = *p.mutable_rapidexecstate();
    if (present(r)) {
      const int v = r.below(3);
      o.rapid_exec_state.has_state = true;
      o.rapid_exec_state.state = static_cast<RapidExecState>(v);
      m.set_state(static_cast<pb::EgmRapidCtrlExecState_RapidCtrlExecStateType>(v));
    }
  }
  if (r.coin(0.5)) o.has_measured_force = true, fill(r, o.measured_force.force, p.mutable_measuredforce()->mutable_force(), 6);
  if (r.coin(0.6)) p.set_utilizationrate(o.utilization_rate = r.value()), o.has_utilization_rate = true;
  if (r.coin(0.4)) p.set_moveindex(o.move_index = r.u32()), o.has_move_index = true;
  if (r.coin(0.3)) {
    o.has_collision_info = true;
    pb::EgmCollisionInfo& c = *p.mutable_collisioninfo();
    if (r.coin(0.7)) c.set_collsiontriggered(o.collision_info.collsion_triggered = r.coin(0.5)), o.collision_info.has_collsion_triggered = true;
    fill(r, o.collision_info.coll_det_quota, c.mutable_colldetquota(), 7);
  }
  if (r.coin(0.3)) o.has_rapid_from_robot = true, fill(r, o.rapid_from_robot, *p.mutable_rapidfromrobot());
  if (r.coin(0.3)) o.has_torque_ref = true, fill(r, o.torque_ref, *p.mutable_torqueref());
}

void fill(Rng& r, EgmSensor& o, pb::EgmSensor& p) {
  if (r.coin(0.9)) o.has_header = true, fill(r, o.header, *p.mutable_header());
  if (r.coin(0.9)) o.has_planned = true, fill(r, o.planned, *p.mutable_planned());
  if (r.coin(0.6)) {
    o.has_speed_ref = true;
    pb::EgmSpeedRef& s = *p.mutable_speedref();
    if (r.coin(0.8)) o.speed_ref.has_joints = true, fill(r, o.speed_ref.joints, *s.mutable_joints());
    if (r.coin(0.5)) o.speed_ref.has_cartesians = true, fill(r, o.speed_ref.cartesians.value, s.mutable_cartesians()->mutable_value(), 6);
    if (r.coin(0.8)) o.speed_ref.has_external_joints = true, fill(r, o.speed_ref.external_joints, *s.mutable_externaljoints());
  }
  if (r.coin(0.3)) o.has_rapid_to_robot = true, fill(r, o.rapid_to_robot, *p.mutable_rapidtorobot());
}

template <typename M>
std::string ours(const M& m) {
  std::vector<std::uint8_t> buf(encoded_size(m) + 16);
  const std::size_t n = encode(m, buf.data(), buf.size());
  EXPECT_EQ(n, encoded_size(m));
  return std::string(reinterpret_cast<const char*>(buf.data()), n);
}

template <typename M>
DecodeStatus decode_string(const std::string& s, M& out) {
  return decode(reinterpret_cast<const std::uint8_t*>(s.data()), s.size(), out);
}

std::string hex(const std::string& s) {
  static const char* digits = "0123456789abcdef";
  std::string h;
  for (unsigned char c : s) h += {digits[c >> 4], digits[c & 15], ' '};
  return h;
}

// ---------------------------------------------------------------------------------------------

TEST(EgmCodec, FactSheetExample77Bytes) {
  // EgmSensor: header (seqno 1, tm 0, CORRECTION), 6 robot joints and 1 external joint
  EgmSensor s;
  s.has_header = true;
  s.header.has_seqno = s.header.has_tm = s.header.has_mtype = true;
  s.header.seqno = 1;
  s.header.tm = 0;
  s.header.mtype = MessageType::MSGTYPE_CORRECTION;
  s.has_planned = true;
  s.planned.has_joints = s.planned.has_external_joints = true;
  const double joints[6] = {0.0, -130.0, 30.0, 0.0, 40.0, 0.0};
  for (double j : joints) s.planned.joints.joints.push(j);
  s.planned.external_joints.joints.push(135.0);
  const std::string bytes = ours(s);
  ASSERT_EQ(bytes.size(), 77u);

  pb::EgmSensor p;
  p.mutable_header()->set_seqno(1);
  p.mutable_header()->set_tm(0);
  p.mutable_header()->set_mtype(pb::EgmHeader::MSGTYPE_CORRECTION);
  for (double j : joints) p.mutable_planned()->mutable_joints()->add_joints(j);
  p.mutable_planned()->mutable_externaljoints()->add_joints(135.0);
  EXPECT_EQ(hex(bytes), hex(p.SerializeAsString()));

  // the layout of the fact sheet: keys 0x0A header, 0x12 planned, 0x0A joints, 0x1A external,
  // 0x09 per unpacked double
  const std::string expected_prefix = "\x0a\x06\x08\x01\x10\x00\x18\x03\x12\x43\x0a\x36\x09";
  EXPECT_EQ(bytes.substr(0, expected_prefix.size()), expected_prefix);
  EXPECT_EQ(bytes.substr(66, 3), std::string("\x1a\x09\x09", 3));
  double axis7;
  std::memcpy(&axis7, bytes.data() + 69, 8);
  EXPECT_EQ(axis7, 135.0);

  EgmSensor back;
  ASSERT_EQ(decode_string(bytes, back), DecodeStatus::OK);
  EXPECT_EQ(ours(back), bytes);
}

TEST(EgmCodec, RandomRobotMessagesAreByteIdenticalBothWays) {
  Rng r(20240611);
  for (int i = 0; i < 3000; ++i) {
    EgmRobot o;
    pb::EgmRobot p;
    fill(r, o, p);
    const std::string theirs = p.SerializePartialAsString();
    ASSERT_EQ(hex(ours(o)), hex(theirs)) << "message " << i;
    // protobuf bytes -> our struct -> the same bytes
    EgmRobot back;
    ASSERT_EQ(decode_string(theirs, back), DecodeStatus::OK) << "message " << i;
    ASSERT_EQ(ours(back), theirs) << "message " << i;
    // our bytes parse in protobuf to the same message
    pb::EgmRobot parsed;
    ASSERT_TRUE(parsed.ParsePartialFromString(ours(o)));
    ASSERT_EQ(parsed.SerializePartialAsString(), theirs);
  }
}

TEST(EgmCodec, RandomSensorMessagesAreByteIdenticalBothWays) {
  Rng r(7);
  for (int i = 0; i < 3000; ++i) {
    EgmSensor o;
    pb::EgmSensor p;
    fill(r, o, p);
    const std::string theirs = p.SerializePartialAsString();
    ASSERT_EQ(hex(ours(o)), hex(theirs)) << "message " << i;
    EgmSensor back;
    ASSERT_EQ(decode_string(theirs, back), DecodeStatus::OK) << "message " << i;
    ASSERT_EQ(ours(back), theirs) << "message " << i;
  }
}

TEST(EgmCodec, DecodedValuesMatchProtobufFieldByField) {
  pb::EgmRobot p;
  p.mutable_header()->set_seqno(4242);
  p.mutable_header()->set_tm(123456);
  p.mutable_header()->set_mtype(pb::EgmHeader::MSGTYPE_DATA);
  auto* fb = p.mutable_feedback();
  for (double v : {1.5, -130.25, 30.0, 0.125, 40.0, -0.5}) fb->mutable_joints()->add_joints(v);
  fb->mutable_externaljoints()->add_joints(135.0);
  fb->mutable_time()->set_sec(1700000000);
  fb->mutable_time()->set_usec(999999);
  fb->mutable_cartesian()->mutable_pos()->set_x(300);
  fb->mutable_cartesian()->mutable_pos()->set_y(-20);
  fb->mutable_cartesian()->mutable_pos()->set_z(400);
  p.mutable_motorstate()->set_state(pb::EgmMotorState::MOTORS_ON);
  p.mutable_mcistate()->set_state(pb::EgmMCIState::MCI_RUNNING);
  p.mutable_rapidexecstate()->set_state(pb::EgmRapidCtrlExecState::RAPID_RUNNING);
  p.set_mciconvergencemet(true);
  p.set_utilizationrate(12.5);
  EgmRobot o;
  ASSERT_EQ(decode_string(p.SerializeAsString(), o), DecodeStatus::OK);
  EXPECT_TRUE(o.has_header && o.header.has_seqno && o.header.has_tm && o.header.has_mtype);
  EXPECT_EQ(o.header.seqno, 4242u);
  EXPECT_EQ(o.header.tm, 123456u);
  EXPECT_EQ(o.header.mtype, MessageType::MSGTYPE_DATA);
  ASSERT_EQ(o.feed_back.joints.joints.count, 6);
  EXPECT_EQ(o.feed_back.joints.joints.values[1], -130.25);
  EXPECT_EQ(o.feed_back.external_joints.joints.values[0], 135.0);
  EXPECT_EQ(o.feed_back.time.sec, 1700000000u);
  EXPECT_EQ(o.feed_back.time.usec, 999999u);
  EXPECT_EQ(o.feed_back.cartesian.pos.y, -20.0);
  EXPECT_EQ(o.motor_state.state, MotorState::MOTORS_ON);
  EXPECT_EQ(o.mci_state.state, MciState::MCI_RUNNING);
  EXPECT_EQ(o.rapid_exec_state.state, RapidExecState::RAPID_RUNNING);
  EXPECT_TRUE(o.has_mci_convergence_met && o.mci_convergence_met);
  EXPECT_EQ(o.utilization_rate, 12.5);
  EXPECT_FALSE(o.has_planned || o.has_measured_force || o.has_move_index || o.has_torque_ref);
}

TEST(EgmCodec, MissingFieldsAreAbsentNotErrors) {
  EgmRobot o;
  EXPECT_EQ(decode(nullptr, 0, o), DecodeStatus::OK);  // the empty message
  EXPECT_FALSE(o.has_header || o.has_feed_back);
  pb::EgmRobot p;
  p.mutable_feedback()->mutable_cartesian()->mutable_pos()->set_x(1.0);  // y and z (required) missing
  ASSERT_EQ(decode_string(p.SerializePartialAsString(), o), DecodeStatus::OK);
  EXPECT_TRUE(o.feed_back.cartesian.pos.has_x);
  EXPECT_FALSE(o.feed_back.cartesian.pos.has_y || o.feed_back.cartesian.pos.has_z);
  EXPECT_FALSE(o.has_header);
}

TEST(EgmCodec, UnknownFieldsOfEveryWireTypeAreSkipped) {
  pb::EgmRobot p;
  p.mutable_header()->set_seqno(9);
  for (double v : {1.0, 2.0, 3.0, 4.0, 5.0, 6.0}) p.mutable_feedback()->mutable_joints()->add_joints(v);
  const std::string clean = p.SerializeAsString();
  auto* u = p.mutable_unknown_fields();
  u->AddVarint(99, 123456789);
  u->AddFixed32(100, 0xdeadbeef);
  u->AddFixed64(101, 0x0123456789abcdefull);
  u->AddLengthDelimited(102, std::string("\x00\x01\x02garbage", 10));
  auto* g = u->AddGroup(103);
  g->AddVarint(1, 5);
  g->AddGroup(2)->AddFixed64(3, 7);  // nested group
  // unknown fields inside a nested message too
  p.mutable_feedback()->mutable_joints()->mutable_unknown_fields()->AddVarint(2, 77);
  p.mutable_header()->mutable_unknown_fields()->AddLengthDelimited(17, "x");
  const std::string noisy = p.SerializeAsString();
  ASSERT_GT(noisy.size(), clean.size());
  EgmRobot o;
  ASSERT_EQ(decode_string(noisy, o), DecodeStatus::OK);
  EXPECT_EQ(ours(o), clean);
  // RobotWare 7 fields unknown to an RobotWare 6 reader are what this looks like on the wire;
  // and a known field with the wrong wire type is skipped like protobuf does
  std::string wrong_type = clean + std::string("\x0d\x01\x02\x03\x04", 5);  // field 1 as fixed32
  ASSERT_EQ(decode_string(wrong_type, o), DecodeStatus::OK);
  pb::EgmRobot q;
  ASSERT_TRUE(q.ParseFromString(wrong_type));
  q.DiscardUnknownFields();
  EXPECT_EQ(ours(o), q.SerializeAsString());
}

TEST(EgmCodec, PackedAndUnpackedRepeatedDoublesDecodeAlike) {
  // EgmSensor { planned { joints { joints: packed [1.5, -2.5, 3.25] } externalJoints { 135 } } }
  auto le = [](double v) {
    std::string s(8, '\0');
    std::memcpy(s.data(), &v, 8);
    return s;
  };
  const std::string packed_list = std::string("\x0a\x18", 2) + le(1.5) + le(-2.5) + le(3.25);
  const std::string ext = std::string("\x09", 1) + le(135.0);
  const std::string planned = std::string("\x0a", 1) + char(packed_list.size()) + packed_list + "\x1a" +
                              char(ext.size()) + ext;
  const std::string msg = std::string("\x12", 1) + char(planned.size()) + planned;
  EgmSensor o;
  ASSERT_EQ(decode_string(msg, o), DecodeStatus::OK);
  ASSERT_EQ(o.planned.joints.joints.count, 3);
  EXPECT_EQ(o.planned.joints.joints.values[0], 1.5);
  EXPECT_EQ(o.planned.joints.joints.values[2], 3.25);
  EXPECT_EQ(o.planned.external_joints.joints.values[0], 135.0);
  pb::EgmSensor p;
  ASSERT_TRUE(p.ParseFromString(msg));
  EXPECT_EQ(ours(o), p.SerializeAsString());  // both re-encode unpacked
  // a packed run and single values mixed append in order
  const std::string mixed_list = std::string("\x0a\x10", 2) + le(1.0) + le(2.0) + "\x09" + le(3.0);
  EgmJoints j;
  EgmSensor m;
  const std::string planned2 = std::string("\x0a", 1) + char(mixed_list.size()) + mixed_list;
  ASSERT_EQ(decode_string(std::string("\x12", 1) + char(planned2.size()) + planned2, m), DecodeStatus::OK);
  ASSERT_EQ(m.planned.joints.joints.count, 3);
  EXPECT_EQ(m.planned.joints.joints.values[2], 3.0);
  // a packed run whose length is not a multiple of 8 is malformed (protobuf agrees)
  const std::string bad_list = std::string("\x0a\x07", 2) + le(1.0).substr(0, 7);
  const std::string bad = std::string("\x12\x0b\x0a\x09", 4) + bad_list;
  EXPECT_EQ(decode_string(bad, o), DecodeStatus::BAD_LENGTH);
  EXPECT_FALSE(p.ParseFromString(bad));
}

TEST(EgmCodec, RepeatedNestedMessagesMergeLikeProtobuf) {
  pb::EgmRobot a, b;
  a.mutable_header()->set_seqno(1);
  a.mutable_feedback()->mutable_joints()->add_joints(1.0);
  b.mutable_header()->set_tm(5);
  b.mutable_feedback()->mutable_joints()->add_joints(2.0);
  b.set_utilizationrate(3.0);
  const std::string both = a.SerializeAsString() + b.SerializeAsString();
  pb::EgmRobot merged;
  ASSERT_TRUE(merged.ParseFromString(both));
  EgmRobot o;
  ASSERT_EQ(decode_string(both, o), DecodeStatus::OK);
  EXPECT_EQ(ours(o), merged.SerializeAsString());
  EXPECT_EQ(o.feed_back.joints.joints.count, 2);
}

TEST(EgmCodec, RobotWare7MeasuredForceLayoutIsRead) {
  // RobotWare 7: EgmMeasuredForce { fcActive = 1 (bool), force = 2 (doubles) }
  auto le = [](double v) {
    std::string s(8, '\0');
    std::memcpy(s.data(), &v, 8);
    return s;
  };
  const std::string mf = std::string("\x08\x01\x11", 3) + le(10.0) + "\x11" + le(-2.0);
  const std::string msg = std::string("\x4a", 1) + char(mf.size()) + mf;
  EgmRobot o;
  ASSERT_EQ(decode_string(msg, o), DecodeStatus::OK);
  EXPECT_TRUE(o.measured_force.has_fc_active && o.measured_force.fc_active);
  ASSERT_EQ(o.measured_force.force.count, 2);
  EXPECT_EQ(o.measured_force.force.values[1], -2.0);
  // and the RobotWare 6 layout of our egm.proto
  pb::EgmRobot p;
  p.mutable_measuredforce()->add_force(4.0);
  ASSERT_EQ(decode_string(p.SerializeAsString(), o), DecodeStatus::OK);
  EXPECT_FALSE(o.measured_force.has_fc_active);
  ASSERT_EQ(o.measured_force.force.count, 1);
  EXPECT_EQ(o.measured_force.force.values[0], 4.0);
}

TEST(EgmCodec, OverCapacityIsAStatus) {
  pb::EgmRobot p;
  for (int i = 0; i < kMaxJointValues + 1; ++i) p.mutable_feedback()->mutable_joints()->add_joints(i);
  EgmRobot o;
  EXPECT_EQ(decode_string(p.SerializeAsString(), o), DecodeStatus::TOO_MANY_VALUES);
  EgmSensor s;
  s.has_header = true;
  s.header.has_seqno = true;
  std::uint8_t tiny[3];
  EXPECT_EQ(encode(s, tiny, sizeof tiny), 0u);  // needs 4 bytes
  std::uint8_t four[4];
  EXPECT_EQ(encode(s, four, sizeof four), 4u);
}

// Every prefix of a valid message: accepted exactly when protobuf accepts it.
TEST(EgmCodec, TruncationAgreesWithProtobuf) {
  Rng r(99);
  int rejected = 0;
  for (int i = 0; i < 40; ++i) {
    EgmRobot o;
    pb::EgmRobot p;
    fill(r, o, p);
    const std::string full = p.SerializePartialAsString();
    for (std::size_t n = 0; n < full.size(); ++n) {
      const std::string cut = full.substr(0, n);
      EgmRobot d;
      const DecodeStatus st = decode_string(cut, d);
      pb::EgmRobot q;
      const bool theirs = q.ParsePartialFromString(cut);
      ASSERT_EQ(st == DecodeStatus::OK, theirs) << "prefix " << n << " of message " << i << ": " << to_string(st);
      if (st == DecodeStatus::OK) {
        ASSERT_EQ(ours(d), q.SerializePartialAsString());
      } else {
        ++rejected;
      }
    }
  }
  EXPECT_GT(rejected, 1000);
}

// Mutated messages: never a crash; accepted only when protobuf accepts; then the same content.
TEST(EgmCodec, MutatedInputAgreesWithProtobuf) {
  Rng r(5);
  int accepted = 0, rejected = 0;
  for (int i = 0; i < 20000; ++i) {
    EgmRobot o;
    pb::EgmRobot p;
    fill(r, o, p);
    std::string s = p.SerializePartialAsString();
    const int edits = 1 + r.below(4);
    for (int e = 0; e < edits && !s.empty(); ++e) {
      const std::size_t at = static_cast<std::size_t>(r.below(static_cast<int>(s.size())));
      switch (r.below(4)) {
        case 0: s[at] = static_cast<char>(s[at] ^ (1 << r.below(8))); break;
        case 1: s[at] = static_cast<char>(r.below(256)); break;
        case 2: s.erase(at, 1 + static_cast<std::size_t>(r.below(3))); break;
        default: s.insert(at, 1, static_cast<char>(r.below(256))); break;
      }
    }
    EgmRobot d;
    const DecodeStatus st = decode_string(s, d);
    pb::EgmRobot q;
    const bool theirs = q.ParsePartialFromString(s);
    if (st == DecodeStatus::OK) {
      ++accepted;
      ASSERT_TRUE(theirs) << "we accepted what protobuf rejects: " << hex(s);
      // our decoder also reads the RobotWare 7 measuredForce layout, which our egm.proto does not
      // describe; compare everything else
      d.has_measured_force = false;
      q.clear_measuredforce();
      q.DiscardUnknownFields();
      ASSERT_EQ(hex(ours(d)), hex(q.SerializePartialAsString())) << "input " << hex(s);
    } else {
      ++rejected;
      if (theirs) {
        ASSERT_TRUE(st == DecodeStatus::TOO_MANY_VALUES || st == DecodeStatus::TOO_DEEP)
            << to_string(st) << " for input protobuf accepts: " << hex(s);
      }
    }
  }
  EXPECT_GT(accepted, 200);
  EXPECT_GT(rejected, 200);
}

TEST(EgmCodec, GarbageNeverCrashes) {
  Rng r(3);
  std::uint8_t buf[256];
  int ok = 0;
  for (int i = 0; i < 20000; ++i) {
    const int n = r.below(static_cast<int>(sizeof buf));
    for (int k = 0; k < n; ++k) buf[k] = static_cast<std::uint8_t>(r.below(256));
    EgmRobot o;
    EgmSensor s;
    ok += decode(buf, static_cast<std::size_t>(n), o) == DecodeStatus::OK;
    ok += decode(buf, static_cast<std::size_t>(n), s) == DecodeStatus::OK;
  }
  EXPECT_LT(ok, 40000);  // random bytes are mostly rejected, and nothing crashed on the way
  // hostile shapes
  const std::string deep_group = std::string(40, '\x1b');  // 40 nested start-group tags, field 3
  EgmRobot o;
  EXPECT_NE(decode_string(deep_group, o), DecodeStatus::OK);
  const std::string long_varint = std::string("\x08", 1) + std::string(11, '\xff');
  EXPECT_EQ(decode_string(long_varint, o), DecodeStatus::BAD_VARINT);
  EXPECT_EQ(decode_string(std::string("\x0a\x7f", 2), o), DecodeStatus::TRUNCATED);  // length past the end
  EXPECT_EQ(decode_string(std::string("\x00", 1), o), DecodeStatus::BAD_FIELD);
  EXPECT_EQ(decode_string(std::string("\x0f", 1), o), DecodeStatus::BAD_WIRE_TYPE);
  EXPECT_EQ(decode_string(std::string("\x0c", 1), o), DecodeStatus::BAD_WIRE_TYPE);  // stray end-group
}

// The 7th axis on the wire, both arms and both directions, read back through protobuf.
TEST(EgmCodec, SeventhAxisGoesToExternalJointsZero) {
  for (Arm arm : {Arm::LEFT, Arm::RIGHT}) {
    const auto home = yumi_home_pose(arm);  // chain [0, -130, +-135, 30, 0, 40, 0] deg
    EgmSensor s;
    s.has_planned = true;
    s.planned.has_joints = s.planned.has_external_joints = true;
    s.planned.joints.joints.count = 6;
    s.planned.external_joints.joints.count = 1;
    chain_to_egm(home.data(), s.planned.joints.joints.values, s.planned.external_joints.joints.values[0]);
    pb::EgmSensor p;
    ASSERT_TRUE(p.ParseFromString(ours(s)));
    const double rapid[6] = {0, -130, 30, 0, 40, 0};  // RAPID jointtarget robax, deg
    ASSERT_EQ(p.planned().joints().joints_size(), 6);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(p.planned().joints().joints(i), rapid[i], 1e-12) << "axis " << i + 1;
    ASSERT_EQ(p.planned().externaljoints().joints_size(), 1);
    EXPECT_NEAR(p.planned().externaljoints().joints(0), arm == Arm::LEFT ? 135.0 : -135.0, 1e-12);
  }
}

}  // namespace
}  // namespace pliant::egm

namespace pliant::egm {
namespace {

// Hand-picked corner cases of the wire format; ours must accept exactly what protobuf accepts.
TEST(EgmCodec, WireFormatCornerCasesAgreeWithProtobuf) {
  const std::vector<std::string> cases = {
      std::string("\x88\x80\x80\x80\x80\x00\x01", 7),          // key padded to 6 bytes
      std::string("\x88\x80\x80\x80\x00\x01", 6),              // key padded to 5 bytes
      std::string("\xff\xff\xff\xff\x7f\x00", 6),              // 5-byte key above 2^32
      std::string("\xf8\xff\xff\xff\x0f\x00", 6),              // field 2^29 - 1, varint
      std::string("\xf8\xff\xff\xff\x1f\x00", 6),              // 5-byte key just above 2^32
      std::string("\x0a\x80\x80\x80\x80\x00", 6),              // length padded to 5 bytes
      std::string("\x0a\x80\x80\x80\x80\x80\x00", 7),          // length padded to 6 bytes
      std::string("\x0a\xff\xff\xff\xff\x0f", 6),              // length 2^32 - 1
      std::string("\x30\xff\xff\xff\xff\xff\xff\xff\xff\xff\x7f", 11),  // 10-byte varint, high bits
      std::string("\x30\xff\xff\xff\xff\xff\xff\xff\xff\xff\x01", 11),  // 10-byte varint
      std::string("\x30\x80\x80\x80\x80\x80\x80\x80\x80\x80\x00", 11),  // padded zero
      std::string("\x01\x00\x00\x00\x00\x00\x00\x00\x00", 9),  // field 0, fixed64
      std::string("\x02\x00", 2),                              // field 0, length 0
      std::string("\x0a\x0b\x18\x83\x80\x80\x80\x10", 8),      // enum: bad inner length
      std::string("\x0a\x06\x18\x83\x80\x80\x80\x10", 8),      // enum 2^32 + 3 (truncates to 3)
      std::string("\x0a\x0b\x18\xff\xff\xff\xff\xff\xff\xff\xff\xff\x01", 13),  // enum -1
      std::string("\x0a\x02\x18\x07", 4),                      // enum value 7 (not in the enum)
      std::string("\x0a\x02\x0c\x00", 4),                      // end-group inside a nested message
      std::string("\x0a\x03\x1b\x1c\x00", 5),                  // empty group inside (field 3)
      std::string("\x0a\x02\x1b\x24", 4),                      // group closed by another field's end
      std::string("\x9b\x06\x08\x01\x9c\x06", 6),              // unknown group 99 with a varint inside
      std::string("\x4a\x03\x12\x01\x00", 5),                  // measuredForce field 2, 1-byte payload
      std::string("\x4a\x0a\x12\x08\x00\x00\x00\x00\x00\x00\xf0\x3f", 12),  // ... and 8 bytes
      std::string("\x4a\x02\x08\x01", 4),                      // measuredForce field 1 as a varint
      std::string("\x51\x00\x00\x00\x00\x00\x00\x00", 8),      // truncated double
      std::string("\x55\x00\x00\x00\x00", 5),                  // utilizationRate as fixed32
  };
  for (const std::string& s : cases) {
    EgmRobot d;
    const DecodeStatus st = decode_string(s, d);
    pb::EgmRobot q;
    const bool theirs = q.ParsePartialFromString(s);
    EXPECT_EQ(st == DecodeStatus::OK, theirs) << hex(s) << " -> " << to_string(st);
    if (st == DecodeStatus::OK && theirs) {
      d.has_measured_force = false;
      q.clear_measuredforce();
      q.DiscardUnknownFields();
      EXPECT_EQ(hex(ours(d)), hex(q.SerializePartialAsString())) << hex(s);
    }
  }
}

}  // namespace
}  // namespace pliant::egm
