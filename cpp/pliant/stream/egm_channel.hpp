#pragma once
/// @file
/// One EGM channel = one YuMi arm (mechanical unit ROB_L or ROB_R): a UDP socket and the
/// real-time thread that answers every EgmRobot from the controller with an EgmSensor joint
/// reference computed by the trajectory generator.
///
/// Per datagram wake-up: drain the socket, keep the newest EgmRobot from the configured
/// controller, advance the generator by the controller cycles that passed (seqno difference),
/// encode and send the reply to the datagram's source. Safety is enforced here whatever the
/// caller sends: hard joint limits, velocity and acceleration limits, smooth stops, hold on stale
/// targets, the measured position as the first reply of every session, no NaN on the wire.
/// Nothing in that path allocates, locks, throws, logs or touches files; Python never runs on
/// this thread.

#include <pliant/stream/egm_codec.hpp>
#include <pliant/stream/egm_messages.hpp>
#include <pliant/stream/realtime_buffers.hpp>
#include <pliant/stream/trajectory_generator.hpp>
#include <pliant/stream/udp_socket.hpp>
#include <pliant/stream/yumi_joints.hpp>

#include <array>
#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

namespace pliant {

/// State of a channel.
enum class ChannelState : std::uint8_t {
  WAITING = 0,  ///< no session: waiting for the controller's first EgmRobot
  RUNNING,      ///< session active, following a fresh target
  HOLDING,      ///< session active, no target (or session start): stopping / holding position
  STALE,        ///< session active, the target is older than target_timeout: stopping / holding
  ERROR,        ///< the controller's messages cannot be answered (bad feedback) or replies fail
};

/// Why a channel changed state.
enum class StateReason : std::uint8_t {
  STARTED = 0,         ///< channel started, waiting for the controller
  SESSION_STARTED,     ///< first EgmRobot of a session: holding the measured position
  CONTROLLER_RESTART,  ///< controller seqno went back (to 0) or jumped: new session, holding measured
  CONTROLLER_SILENT,   ///< no EgmRobot for session_timeout: session over
  TARGET_FRESH,        ///< following the target
  NO_TARGET,           ///< no target set: holding
  TARGET_STALE,        ///< target older than target_timeout: stopping, then holding
  BAD_FEEDBACK,        ///< EgmRobot without seqno or 6 + 1 finite feedback joints (at a session's
                       ///< start, or three in a row): not answered
  SEND_FAILED,         ///< three replies in a row could not be sent
  STOPPED,             ///< channel stopped
};

const char* to_string(ChannelState state) noexcept;
const char* to_string(StateReason reason) noexcept;

/// Configuration of one channel (validated by EgmChannel's constructor).
struct ChannelConfig {
  Arm arm = Arm::LEFT;
  /// Local address to bind (dotted quad). "0.0.0.0" (the default) listens on every interface,
  /// which a real controller needs; tests and the simulator use "127.0.0.1".
  std::string bind_address = "0.0.0.0";
  /// Local UDP port; 0 picks an ephemeral port (see EgmChannel::port()). Defaults 6511 (left) and
  /// 6512 (right), the ports abb_robot_driver's YuMi example configures on the controller.
  std::uint16_t port = 6511;
  /// The only address datagrams are accepted from (the YuMi service port is 192.168.125.1).
  std::string controller_address = "192.168.125.1";
  /// The only source port accepted; 0 accepts any source port of controller_address.
  std::uint16_t controller_port = 0;
  /// Limits enforced on every reply (chain order, SI units).
  MotionLimits limits = MotionLimits::yumi();
  /// Controller cycle (s) the generator advances per seqno step; 4 ms is EGM's shortest sample
  /// rate, so the default can only make the robot slower than commanded, never faster.
  double cycle_time = 0.004;
  /// A target older than this (s) is stale: the arm stops smoothly and holds.
  double target_timeout = 0.5;
  /// Controller silence (s) that ends a session; the next EgmRobot starts a new one.
  double session_timeout = 0.5;
  /// A seqno at most this far behind the last one is a late duplicate (dropped); further back
  /// means the controller restarted.
  std::uint32_t reorder_window = 4;
  /// Also send the generator's joint velocity as speedRef feed-forward (deg/s).
  bool send_speed_ref = false;
  /// SCHED_FIFO priority for the socket thread (1..99; 0 = leave the default policy). Needs
  /// CAP_SYS_NICE; ChannelSnapshot::realtime tells whether it was granted.
  int realtime_priority = 0;

  /// Defaults for an arm: port 6511 for LEFT, 6512 for RIGHT.
  static ChannelConfig defaults(Arm arm);
  /// @throws std::invalid_argument naming the field.
  void validate() const;
};

/// Counters of a channel since start (datagrams, replies and drops by reason).
struct ChannelCounters {
  std::uint64_t datagrams = 0;    ///< datagrams read from the socket
  std::uint64_t replies = 0;      ///< EgmSensor replies sent
  std::uint64_t sessions = 0;     ///< sessions started (first message, after silence, or restart)
  std::uint64_t restarts = 0;     ///< sessions started because the controller restarted
  std::uint64_t foreign = 0;      ///< dropped: not from the configured controller address/port
  std::uint64_t malformed = 0;    ///< dropped: not a decodable EgmRobot, or oversized
  std::uint64_t unusable = 0;     ///< dropped: no seqno or no 6 + 1 finite feedback joints
  std::uint64_t superseded = 0;   ///< dropped: an EgmRobot of a later cycle was queued behind it
  std::uint64_t duplicates = 0;   ///< dropped: the seqno was already answered or queued
  std::uint64_t reordered = 0;    ///< dropped: older than the last answered or queued seqno
  std::uint64_t lost = 0;         ///< controller messages never received (seqno gaps)
  std::uint64_t send_errors = 0;  ///< replies the socket refused
  std::uint64_t cycles = 0;       ///< controller cycles the generator advanced
  std::uint64_t stale_replies = 0;  ///< replies sent while the target was stale
};

/// What a channel publishes after every reply or state change (latest value, lock-free).
struct ChannelSnapshot {
  ChannelState state = ChannelState::WAITING;
  bool in_session = false;
  bool has_measured = false;
  bool has_target = false;
  bool realtime = false;  ///< SCHED_FIFO granted
  std::uint32_t controller_seqno = 0;  ///< last answered EgmRobot
  std::uint32_t reply_seqno = 0;       ///< last EgmSensor sent
  std::array<double, kArmJoints> measured{};            ///< rad, feedBack of the last answered EgmRobot
  std::array<double, kArmJoints> controller_planned{};  ///< rad, planned of that EgmRobot (if sent)
  bool has_controller_planned = false;
  std::array<double, kArmJoints> commanded{};           ///< rad, last reference sent
  std::array<double, kArmJoints> commanded_velocity{};  ///< rad/s, generator velocity of that reference
  std::array<double, kArmJoints> target{};              ///< rad, clamped target in use
  double target_age = 0;    ///< s, age of the target when the last reply was built
  double session_time = 0;  ///< s of controller time in the current session
  bool has_motor_state = false;
  egm::MotorState motor_state = egm::MotorState::MOTORS_UNDEFINED;
  bool has_mci_state = false;
  egm::MciState mci_state = egm::MciState::MCI_UNDEFINED;
  bool has_rapid_exec_state = false;
  egm::RapidExecState rapid_exec_state = egm::RapidExecState::RAPID_UNDEFINED;
  bool mci_convergence_met = false;
  bool has_utilization_rate = false;
  double utilization_rate = 0;  ///< percent
  /// Largest velocity / acceleration of the references sent (rad/s, rad/s^2), estimated from
  /// consecutive replies over controller time, over all sessions since start.
  std::array<double, kArmJoints> max_velocity{};
  std::array<double, kArmJoints> max_acceleration{};
  /// Intervals between controller datagrams (kernel receive times): mean, standard deviation
  /// (the cycle jitter) and largest, in s.
  double interval_mean = 0, interval_std = 0, interval_max = 0;
  double cpu_seconds = 0;  ///< CPU time of the socket thread
  ChannelCounters counters;
};

/// A state change, queued by the socket thread for whoever polls.
struct StateEvent {
  Arm arm = Arm::LEFT;
  ChannelState from = ChannelState::WAITING;
  ChannelState to = ChannelState::WAITING;
  StateReason reason = StateReason::STARTED;
  double time = 0;                     ///< s since the channel started
  std::uint32_t controller_seqno = 0;  ///< seqno of the EgmRobot that caused it (if any)
};

class EgmChannel {
 public:
  /// @throws std::invalid_argument for an invalid configuration
  explicit EgmChannel(const ChannelConfig& config);
  ~EgmChannel();
  EgmChannel(const EgmChannel&) = delete;
  EgmChannel& operator=(const EgmChannel&) = delete;

  /// Bind the socket (idempotent). @throws std::runtime_error when the port cannot be bound.
  void open();
  /// open(), then start the socket thread. @throws std::runtime_error as open()
  void start();
  /// Stop the thread (within about 10 ms) and close the socket. Safe to call twice.
  void stop() noexcept;
  bool running() const noexcept { return running_.load(); }
  /// The bound UDP port (0 before open()).
  std::uint16_t port() const noexcept { return socket_.local_port(); }
  const ChannelConfig& config() const noexcept { return config_; }

  /// One wake-up of the socket thread: wait up to timeout seconds for datagrams, drain them and
  /// answer the newest EgmRobot. Returns 1 if a reply was sent, else 0. This is the whole
  /// per-packet path; the thread calls it in a loop, tests may call it directly on an open()ed,
  /// not start()ed channel.
  int service(double timeout) noexcept;

  /// Set the target (7 values, rad, chain order), clamped into the limits; stamped now.
  /// Returns how many joints were clamped. @throws std::invalid_argument on NaN/Inf (nothing is
  /// stored then).
  int set_target(const double* chain7);
  /// Drop the target: the arm stops smoothly and holds (state HOLDING).
  void clear_target() noexcept;
  /// Joints clamped by set_target since construction.
  std::uint64_t targets_clamped() const noexcept { return clamped_.load(); }

  /// Latest snapshot published by the socket thread.
  ChannelSnapshot snapshot() const;
  /// Reply latency: kernel receive of the answered EgmRobot to sendto() returning.
  const DurationHistogram& latency() const noexcept { return latency_; }
  /// User-space part of it: datagram read to sendto() returning.
  const DurationHistogram& processing() const noexcept { return processing_; }
  /// Intervals between consecutive controller datagrams (kernel receive times).
  const DurationHistogram& intervals() const noexcept { return intervals_; }

  /// Move up to max queued state events into out; returns how many.
  std::size_t poll_events(StateEvent* out, std::size_t max);
  /// Events lost because the queue was full.
  std::uint64_t events_dropped() const noexcept { return events_dropped_.load(); }

 private:
  struct Target {
    bool valid = false;
    std::array<double, kArmJoints> q{};
    std::int64_t time_ns = 0;
  };

  void run() noexcept;
  void on_idle(std::int64_t now_ns) noexcept;
  int answer(const egm::EgmRobot& msg, const Datagram& dgram, std::int64_t read_ns, int superseded) noexcept;
  void set_state(ChannelState to, StateReason reason, std::uint32_t seqno, bool always = false) noexcept;
  void publish() noexcept;
  static bool from_feedback(const egm::EgmRobot& msg, double* chain) noexcept;
  static bool usable(const egm::EgmRobot& msg) noexcept;
  bool is_restart(std::uint32_t seqno, std::uint32_t previous) const noexcept;

  ChannelConfig config_;
  Endpoint controller_{};
  std::uint32_t bind_address_ = 0;
  UdpSocket socket_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> stop_requested_{false};
  std::int64_t start_ns_ = 0;

  // socket-thread state
  TrajectoryGenerator generator_;
  MotionMonitor monitor_;
  ChannelState state_ = ChannelState::WAITING;
  bool in_session_ = false;
  std::uint32_t last_seqno_ = 0;
  std::uint32_t reply_seqno_ = 0;
  std::uint64_t session_cycles_ = 0;
  std::int64_t last_heard_ns_ = 0;     // steady time of the last usable EgmRobot
  std::int64_t last_interval_rt_ = 0;  // kernel time of the last controller datagram
  double interval_n_ = 0, interval_mean_ = 0, interval_m2_ = 0;
  int consecutive_send_errors_ = 0;
  int consecutive_unusable_ = 0;
  std::uint64_t wakeups_ = 0;
  ChannelSnapshot snap_;  // the socket thread's working copy
  egm::EgmRobot rx_msg_[2];
  egm::EgmSensor tx_msg_;
  std::uint8_t rx_buf_[egm::kMaxDatagram];
  std::uint8_t tx_buf_[egm::kMaxDatagram];

  // hand-offs
  TripleBuffer<Target> target_;
  std::mutex target_writer_;
  std::atomic<std::uint64_t> clamped_{0};
  mutable TripleBuffer<ChannelSnapshot> snapshots_;
  mutable std::mutex snapshot_reader_;
  SpscRing<StateEvent, 256> events_;
  std::mutex event_reader_;
  std::atomic<std::uint64_t> events_dropped_{0};
  DurationHistogram latency_, processing_, intervals_;
};

}  // namespace pliant
