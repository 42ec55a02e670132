#pragma once
/// @file
/// Plain, fixed-size mirrors of the EGM messages of egm.proto (package abb.egm), for the
/// allocation-free codec in egm_codec.hpp. Every field carries a presence flag (`has_...`), the
/// proto2 semantics, so decoding and re-encoding reproduces protobuf's bytes exactly; required
/// fields of nested messages are tracked the same way (decoding is lenient about them, like
/// protobuf's ParsePartial). Repeated fields hold at most their capacity; a message with more
/// values is reported by the decoder, not truncated.
///
/// Units are those of the wire: degrees, mm, deg/s, mm/s, ms.

#include <cstdint>

namespace pliant::egm {

/// Capacity of EgmJoints (ABB allows 6 values per repeated field; 12 covers 6 robot + 6
/// external axes should a controller ever send them in one list).
inline constexpr int kMaxJointValues = 12;
/// Capacity of the other repeated double fields except RAPID dnum.
inline constexpr int kMaxListValues = 12;
/// Capacity of EgmRAPIDdata.dnum (ABB's limit).
inline constexpr int kMaxDnumValues = 40;

/// A repeated double field of at most N values.
template <int N>
struct DoubleList {
  static constexpr int capacity = N;
  int count = 0;
  double values[N] = {};

  void clear() { count = 0; }
  /// Append a value; false (and nothing stored) when full.
  bool push(double v) {
    if (count >= N) return false;
    values[count++] = v;
    return true;
  }
};

enum class MessageType : std::uint32_t {
  MSGTYPE_UNDEFINED = 0,
  MSGTYPE_COMMAND = 1,
  MSGTYPE_DATA = 2,
  MSGTYPE_CORRECTION = 3,
  MSGTYPE_PATH_CORRECTION = 4,
};

enum class MotorState : std::uint32_t { MOTORS_UNDEFINED = 0, MOTORS_ON = 1, MOTORS_OFF = 2 };

enum class MciState : std::uint32_t { MCI_UNDEFINED = 0, MCI_ERROR = 1, MCI_STOPPED = 2, MCI_RUNNING = 3 };

enum class RapidExecState : std::uint32_t { RAPID_UNDEFINED = 0, RAPID_STOPPED = 1, RAPID_RUNNING = 2 };

struct EgmHeader {
  bool has_seqno = false;
  std::uint32_t seqno = 0;
  bool has_tm = false;
  std::uint32_t tm = 0;  ///< ms
  bool has_mtype = false;
  MessageType mtype = MessageType::MSGTYPE_UNDEFINED;
};

struct EgmCartesian {  ///< mm
  bool has_x = false, has_y = false, has_z = false;
  double x = 0, y = 0, z = 0;
  void set(double x_, double y_, double z_) {
    has_x = has_y = has_z = true;
    x = x_, y = y_, z = z_;
  }
};

struct EgmQuaternion {
  bool has_u0 = false, has_u1 = false, has_u2 = false, has_u3 = false;
  double u0 = 0, u1 = 0, u2 = 0, u3 = 0;
  void set(double a, double b, double c, double d) {
    has_u0 = has_u1 = has_u2 = has_u3 = true;
    u0 = a, u1 = b, u2 = c, u3 = d;
  }
};

struct EgmEuler {  ///< degrees
  bool has_x = false, has_y = false, has_z = false;
  double x = 0, y = 0, z = 0;
  void set(double x_, double y_, double z_) {
    has_x = has_y = has_z = true;
    x = x_, y = y_, z = z_;
  }
};

struct EgmClock {  ///< since 1970-01-01
  bool has_sec = false, has_usec = false;
  std::uint64_t sec = 0, usec = 0;
  void set(std::uint64_t s, std::uint64_t us) {
    has_sec = has_usec = true;
    sec = s, usec = us;
  }
};

struct EgmTimestamp {
  bool has_sec = false, has_nsec = false;
  std::uint64_t sec = 0, nsec = 0;
};

struct EgmPose {
  bool has_pos = false;
  EgmCartesian pos;
  bool has_orient = false;
  EgmQuaternion orient;
  bool has_euler = false;
  EgmEuler euler;
};

struct EgmCartesianSpeed {
  DoubleList<6> value;  ///< mm/s (x, y, z), deg/s (rx, ry, rz)
};

/// EgmJoints: degrees (rotational axes) or mm (linear axes).
struct EgmJoints {
  DoubleList<kMaxJointValues> joints;
};

/// EgmPlanned and EgmFeedBack share this layout.
struct EgmJointSpace {
  bool has_joints = false;
  EgmJoints joints;
  bool has_cartesian = false;
  EgmPose cartesian;
  bool has_external_joints = false;
  EgmJoints external_joints;
  bool has_time = false;
  EgmClock time;
  bool has_time_stamp = false;
  EgmTimestamp time_stamp;
};
using EgmPlanned = EgmJointSpace;
using EgmFeedBack = EgmJointSpace;

struct EgmSpeedRef {
  bool has_joints = false;
  EgmJoints joints;  ///< deg/s
  bool has_cartesians = false;
  EgmCartesianSpeed cartesians;
  bool has_external_joints = false;
  EgmJoints external_joints;  ///< deg/s
};

struct EgmMotorState {
  bool has_state = false;
  MotorState state = MotorState::MOTORS_UNDEFINED;
};

struct EgmMciState {
  bool has_state = false;
  MciState state = MciState::MCI_UNDEFINED;
};

struct EgmRapidCtrlExecState {
  bool has_state = false;
  RapidExecState state = RapidExecState::RAPID_UNDEFINED;
};

struct EgmTestSignals {
  DoubleList<kMaxListValues> signals;
};

/// Both layouts: RobotWare 6 sends force as field 1; RobotWare 7 sends fcActive = 1 (bool) and
/// force = 2. The decoder reads either; the encoder writes the RobotWare 6 layout of egm.proto.
struct EgmMeasuredForce {
  bool has_fc_active = false;  ///< only from a RobotWare 7 layout
  bool fc_active = false;
  DoubleList<kMaxListValues> force;
};

struct EgmCollisionInfo {
  bool has_collsion_triggered = false;
  bool collsion_triggered = false;
  DoubleList<kMaxListValues> coll_det_quota;
};

struct EgmRapidData {
  bool has_dig_val = false;
  bool dig_val = false;
  DoubleList<kMaxDnumValues> dnum;
};

/// Controller -> sensor.
struct EgmRobot {
  bool has_header = false;
  EgmHeader header;
  bool has_feed_back = false;
  EgmFeedBack feed_back;
  bool has_planned = false;
  EgmPlanned planned;
  bool has_motor_state = false;
  EgmMotorState motor_state;
  bool has_mci_state = false;
  EgmMciState mci_state;
  bool has_mci_convergence_met = false;
  bool mci_convergence_met = false;
  bool has_test_signals = false;
  EgmTestSignals test_signals;
  bool has_rapid_exec_state = false;
  EgmRapidCtrlExecState rapid_exec_state;
  bool has_measured_force = false;
  EgmMeasuredForce measured_force;
  bool has_utilization_rate = false;
  double utilization_rate = 0;  ///< percent
  bool has_move_index = false;
  std::uint32_t move_index = 0;
  bool has_collision_info = false;
  EgmCollisionInfo collision_info;
  bool has_rapid_from_robot = false;
  EgmRapidData rapid_from_robot;
  bool has_torque_ref = false;
  EgmJoints torque_ref;
};

/// Sensor -> controller.
struct EgmSensor {
  bool has_header = false;
  EgmHeader header;
  bool has_planned = false;
  EgmPlanned planned;
  bool has_speed_ref = false;
  EgmSpeedRef speed_ref;
  bool has_rapid_to_robot = false;
  EgmRapidData rapid_to_robot;
};

}  // namespace pliant::egm
