#include <pliant/stream/egm_channel.hpp>

#include <pliant/common/errors.hpp>

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cmath>

namespace pliant {
namespace {

// datagrams read per wake-up before answering, so a flood cannot starve the reply
constexpr int kMaxBatch = 64;
constexpr int kSendErrorsForError = 3;
constexpr int kUnusableForError = 3;

bool all_finite(const double* v, int n) noexcept {
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

std::int64_t seconds_to_ns(double s) { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

}  // namespace

const char* to_string(ChannelState state) noexcept {
  switch (state) {
    case ChannelState::WAITING: return "WAITING";
    case ChannelState::RUNNING: return "RUNNING";
    case ChannelState::HOLDING: return "HOLDING";
    case ChannelState::STALE: return "STALE";
    case ChannelState::ERROR: return "ERROR";
  }
  return "UNKNOWN";
}

const char* to_string(StateReason reason) noexcept {
  switch (reason) {
    case StateReason::STARTED: return "STARTED";
    case StateReason::SESSION_STARTED: return "SESSION_STARTED";
    case StateReason::CONTROLLER_RESTART: return "CONTROLLER_RESTART";
    case StateReason::CONTROLLER_SILENT: return "CONTROLLER_SILENT";
    case StateReason::TARGET_FRESH: return "TARGET_FRESH";
    case StateReason::NO_TARGET: return "NO_TARGET";
    case StateReason::TARGET_STALE: return "TARGET_STALE";
    case StateReason::BAD_FEEDBACK: return "BAD_FEEDBACK";
    case StateReason::SEND_FAILED: return "SEND_FAILED";
    case StateReason::STOPPED: return "STOPPED";
  }
  return "UNKNOWN";
}

ChannelConfig ChannelConfig::defaults(Arm arm) {
  ChannelConfig c;
  c.arm = arm;
  c.port = arm == Arm::LEFT ? 6511 : 6512;
  return c;
}

void ChannelConfig::validate() const {
  if (arm != Arm::LEFT && arm != Arm::RIGHT) throw_invalid("arm must be LEFT or RIGHT");
  parse_ipv4(bind_address, "bind_address");
  parse_ipv4(controller_address, "controller_address");
  limits.validate();
  if (!(cycle_time >= 1e-4 && cycle_time <= 1.0))
    throw_invalid("cycle_time must be in [0.0001, 1] s, got ", cycle_time);
  if (!(target_timeout > 0.0 && std::isfinite(target_timeout)))
    throw_invalid("target_timeout must be a positive number of seconds, got ", target_timeout);
  if (!(session_timeout >= 2.0 * cycle_time && std::isfinite(session_timeout)))
    throw_invalid("session_timeout must be at least two cycles (", 2.0 * cycle_time, " s), got ", session_timeout);
  if (realtime_priority < 0 || realtime_priority > 99)
    throw_invalid("realtime_priority must be in 0..99, got ", realtime_priority);
}

EgmChannel::EgmChannel(const ChannelConfig& config)
    : config_((config.validate(), config)), generator_(config.limits, config.cycle_time) {
  controller_.address = parse_ipv4(config_.controller_address, "controller_address");
  controller_.port = config_.controller_port;
  bind_address_ = parse_ipv4(config_.bind_address, "bind_address");

  // the reply skeleton: header with seqno/tm/CORRECTION, planned joints (6) + externalJoints (1)
  tx_msg_.has_header = true;
  tx_msg_.header.has_seqno = tx_msg_.header.has_tm = tx_msg_.header.has_mtype = true;
  tx_msg_.header.mtype = egm::MessageType::MSGTYPE_CORRECTION;
  tx_msg_.has_planned = true;
  tx_msg_.planned.has_joints = tx_msg_.planned.has_external_joints = true;
  tx_msg_.planned.joints.joints.count = 6;
  tx_msg_.planned.external_joints.joints.count = 1;
  if (config_.send_speed_ref) {
    tx_msg_.has_speed_ref = true;
    tx_msg_.speed_ref.has_joints = tx_msg_.speed_ref.has_external_joints = true;
    tx_msg_.speed_ref.joints.joints.count = 6;
    tx_msg_.speed_ref.external_joints.joints.count = 1;
  }
}

EgmChannel::~EgmChannel() { stop(); }

void EgmChannel::open() {
  if (!socket_.is_open()) socket_.open(bind_address_, config_.port);
}

void EgmChannel::start() {
  if (running_.load()) return;
  open();
  start_ns_ = steady_ns();
  state_ = ChannelState::WAITING;
  in_session_ = false;
  last_heard_ns_ = 0;
  last_interval_rt_ = 0;
  set_state(ChannelState::WAITING, StateReason::STARTED, 0, true);
  publish();
  stop_requested_.store(false);
  running_.store(true);
  thread_ = std::thread([this] { run(); });
}

void EgmChannel::stop() noexcept {
  if (thread_.joinable()) {
    stop_requested_.store(true);
    thread_.join();
    // the socket thread is gone: this thread is now the only producer
    in_session_ = false;
    set_state(ChannelState::WAITING, StateReason::STOPPED, last_seqno_, true);
    publish();
  }
  running_.store(false);
  socket_.close();
}

void EgmChannel::run() noexcept {
  if (config_.realtime_priority > 0) {
    sched_param sp{};
    sp.sched_priority = config_.realtime_priority;
    snap_.realtime = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
  }
  while (!stop_requested_.load(std::memory_order_relaxed)) service(0.01);
  snap_.cpu_seconds = thread_cpu_seconds();
}

int EgmChannel::set_target(const double* chain7) {
  for (int j = 0; j < kArmJoints; ++j)
    if (!std::isfinite(chain7[j]))
      throw_invalid("target of the ", config_.arm == Arm::LEFT ? "left" : "right", " arm, chain joint ", j + 1,
                    " is ", chain7[j], ": targets must be finite (nothing was sent)");
  Target t;
  t.valid = true;
  int clamped = 0;
  for (int j = 0; j < kArmJoints; ++j) {
    const double c = std::clamp(chain7[j], config_.limits.lower[j], config_.limits.upper[j]);
    clamped += c != chain7[j];
    t.q[j] = c;
  }
  t.time_ns = steady_ns();
  std::lock_guard<std::mutex> lock(target_writer_);
  target_.write(t);
  clamped_.fetch_add(static_cast<std::uint64_t>(clamped));
  return clamped;
}

void EgmChannel::clear_target() noexcept {
  std::lock_guard<std::mutex> lock(target_writer_);
  target_.write(Target{});
}

ChannelSnapshot EgmChannel::snapshot() const {
  std::lock_guard<std::mutex> lock(snapshot_reader_);
  snapshots_.update();
  return snapshots_.front();
}

std::size_t EgmChannel::poll_events(StateEvent* out, std::size_t max) {
  std::lock_guard<std::mutex> lock(event_reader_);
  std::size_t n = 0;
  while (n < max && events_.pop(out[n])) ++n;
  return n;
}

void EgmChannel::set_state(ChannelState to, StateReason reason, std::uint32_t seqno, bool always) noexcept {
  if (to == state_ && !always) return;
  StateEvent e;
  e.arm = config_.arm;
  e.from = state_;
  e.to = to;
  e.reason = reason;
  e.time = static_cast<double>(steady_ns() - start_ns_) * 1e-9;
  e.controller_seqno = seqno;
  if (!events_.push(e)) events_dropped_.fetch_add(1, std::memory_order_relaxed);
  state_ = to;
  snap_.state = to;
  snap_.in_session = in_session_;
}

void EgmChannel::publish() noexcept {
  snap_.in_session = in_session_;
  snapshots_.write(snap_);
}

void EgmChannel::on_idle(std::int64_t now_ns) noexcept {
  if (state_ != ChannelState::WAITING && last_heard_ns_ != 0 &&
      now_ns - last_heard_ns_ > seconds_to_ns(config_.session_timeout)) {
    in_session_ = false;
    set_state(ChannelState::WAITING, StateReason::CONTROLLER_SILENT, last_seqno_);
  }
}

bool EgmChannel::from_feedback(const egm::EgmRobot& msg, double* chain) noexcept {
  if (!msg.has_feed_back) return false;
  const egm::EgmFeedBack& fb = msg.feed_back;
  if (!fb.has_joints || fb.joints.joints.count != 6 || !fb.has_external_joints || fb.external_joints.joints.count < 1)
    return false;
  if (!all_finite(fb.joints.joints.values, 6) || !std::isfinite(fb.external_joints.joints.values[0])) return false;
  egm_to_chain(fb.joints.joints.values, fb.external_joints.joints.values[0], chain);
  return true;
}

bool EgmChannel::usable(const egm::EgmRobot& msg) noexcept {
  double chain[kArmJoints];
  return msg.has_header && msg.header.has_seqno && from_feedback(msg, chain);
}

bool EgmChannel::is_restart(std::uint32_t seqno, std::uint32_t previous) const noexcept {
  const auto diff = static_cast<std::int32_t>(seqno - previous);
  const auto max_gap = std::max<std::int64_t>(1, static_cast<std::int64_t>(config_.session_timeout / config_.cycle_time));
  return (seqno == 0 && previous != 0) || diff < -static_cast<std::int32_t>(config_.reorder_window) || diff > max_gap;
}

int EgmChannel::service(double timeout) noexcept {
  if ((++wakeups_ & 15) == 0) snap_.cpu_seconds = thread_cpu_seconds();
  if (!socket_.wait_readable(timeout)) {
    on_idle(steady_ns());
    publish();
    return 0;
  }
  // drain the socket; keep the EgmRobot of the latest controller cycle
  int newest = -1;
  int superseded = 0;  // picks of this batch replaced by a later cycle: received, not lost
  Datagram newest_dgram{};
  std::int64_t newest_read_ns = 0;
  Datagram d{};
  ChannelCounters& c = snap_.counters;
  for (int n = 0; n < kMaxBatch; ++n) {
    if (!socket_.receive(rx_buf_, sizeof rx_buf_, d)) break;
    const std::int64_t read_ns = steady_ns();
    ++c.datagrams;
    if (d.source.address != controller_.address || (controller_.port != 0 && d.source.port != controller_.port)) {
      ++c.foreign;
      continue;
    }
    const int slot = newest == 0 ? 1 : 0;
    const egm::EgmRobot& msg = rx_msg_[slot];
    if (d.truncated || egm::decode(rx_buf_, d.size, rx_msg_[slot]) != egm::DecodeStatus::OK) {
      ++c.malformed;
      continue;
    }
    if (!usable(msg)) {
      // one odd message does not end a session; a controller that only sends such ones does
      ++c.unusable;
      last_heard_ns_ = read_ns;
      if (!in_session_ || ++consecutive_unusable_ >= kUnusableForError) {
        in_session_ = false;
        set_state(ChannelState::ERROR, StateReason::BAD_FEEDBACK, msg.header.seqno);
      }
      continue;
    }
    consecutive_unusable_ = 0;
    if (last_interval_rt_ != 0) {
      const std::int64_t dt_ns = d.rx_realtime_ns - last_interval_rt_;
      intervals_.record(dt_ns);
      // Welford's running mean and variance of the cycle interval
      const double dt = static_cast<double>(dt_ns) * 1e-9;
      interval_n_ += 1.0;
      const double delta = dt - interval_mean_;
      interval_mean_ += delta / interval_n_;
      interval_m2_ += delta * (dt - interval_mean_);
      snap_.interval_mean = interval_mean_;
      snap_.interval_std = interval_n_ > 1 ? std::sqrt(interval_m2_ / (interval_n_ - 1.0)) : 0.0;
      snap_.interval_max = std::max(snap_.interval_max, dt);
    }
    last_interval_rt_ = d.rx_realtime_ns;
    if (newest >= 0) {
      // two in one batch: a later cycle (or a restart) replaces the pick, a late one is dropped
      const std::uint32_t s_new = msg.header.seqno, s_old = rx_msg_[newest].header.seqno;
      const auto diff = static_cast<std::int32_t>(s_new - s_old);
      if (diff == 0) {
        ++c.duplicates;
        continue;
      }
      if (diff < 0 && !is_restart(s_new, s_old)) {
        ++c.reordered;
        continue;
      }
      ++c.superseded;
      ++superseded;
    }
    newest = slot;
    newest_dgram = d;
    newest_read_ns = read_ns;
  }
  int sent = 0;
  if (newest >= 0)
    sent = answer(rx_msg_[newest], newest_dgram, newest_read_ns, superseded);
  else
    on_idle(steady_ns());
  publish();
  return sent;
}

int EgmChannel::answer(const egm::EgmRobot& msg, const Datagram& dgram, std::int64_t read_ns,
                       int superseded) noexcept {
  ChannelCounters& c = snap_.counters;
  const std::uint32_t seqno = msg.header.seqno;
  double measured[kArmJoints];
  from_feedback(msg, measured);  // checked by usable()

  // session bookkeeping: new session, restart, duplicate, late, or the next cycles
  bool fresh = !in_session_;
  bool restart = false;
  std::int64_t steps = 0;
  if (in_session_) {
    const auto diff = static_cast<std::int32_t>(seqno - last_seqno_);
    if (read_ns - last_heard_ns_ > seconds_to_ns(config_.session_timeout)) {
      fresh = true;
    } else if (is_restart(seqno, last_seqno_)) {
      fresh = restart = true;
    } else if (diff == 0) {
      ++c.duplicates;
      last_heard_ns_ = read_ns;
      return 0;
    } else if (diff < 0) {
      ++c.reordered;
      last_heard_ns_ = read_ns;
      return 0;
    } else {
      steps = diff;
      c.lost += static_cast<std::uint64_t>(std::max(0, diff - 1 - superseded));
    }
  }
  last_heard_ns_ = read_ns;
  last_seqno_ = seqno;

  // what the controller told us
  snap_.has_measured = true;
  std::copy(measured, measured + kArmJoints, snap_.measured.begin());
  snap_.controller_seqno = seqno;
  const egm::EgmPlanned& pl = msg.planned;
  snap_.has_controller_planned = msg.has_planned && pl.has_joints && pl.joints.joints.count == 6 &&
                                 pl.has_external_joints && pl.external_joints.joints.count >= 1;
  if (snap_.has_controller_planned)
    egm_to_chain(pl.joints.joints.values, pl.external_joints.joints.values[0], snap_.controller_planned.data());
  snap_.has_motor_state = msg.has_motor_state && msg.motor_state.has_state;
  snap_.motor_state = msg.motor_state.state;
  snap_.has_mci_state = msg.has_mci_state && msg.mci_state.has_state;
  snap_.mci_state = msg.mci_state.state;
  snap_.has_rapid_exec_state = msg.has_rapid_exec_state && msg.rapid_exec_state.has_state;
  snap_.rapid_exec_state = msg.rapid_exec_state.state;
  snap_.mci_convergence_met = msg.has_mci_convergence_met && msg.mci_convergence_met;
  snap_.has_utilization_rate = msg.has_utilization_rate;
  snap_.utilization_rate = msg.utilization_rate;

  target_.update();
  const Target& target = target_.front();
  const std::int64_t now = steady_ns();
  snap_.has_target = target.valid;
  snap_.target = target.q;
  snap_.target_age = target.valid ? static_cast<double>(now - target.time_ns) * 1e-9 : 0.0;

  if (fresh) {
    // the first reply of a session holds the measured position
    in_session_ = true;
    ++c.sessions;
    if (restart) ++c.restarts;
    reply_seqno_ = 0;
    session_cycles_ = 0;
    generator_.reset(measured);
    monitor_.reset();
    set_state(ChannelState::HOLDING, restart ? StateReason::CONTROLLER_RESTART : StateReason::SESSION_STARTED, seqno,
              true);
  } else {
    const bool stale = target.valid && now - target.time_ns > seconds_to_ns(config_.target_timeout);
    if (!target.valid) {
      set_state(ChannelState::HOLDING, StateReason::NO_TARGET, seqno);
    } else if (stale) {
      set_state(ChannelState::STALE, StateReason::TARGET_STALE, seqno);
      ++c.stale_replies;
    } else {
      set_state(ChannelState::RUNNING, StateReason::TARGET_FRESH, seqno);
    }
    for (std::int64_t i = 0; i < steps; ++i) {
      if (target.valid && !stale)
        generator_.step_toward(target.q.data());
      else
        generator_.step_stop();
    }
    session_cycles_ += static_cast<std::uint64_t>(steps);
    c.cycles += static_cast<std::uint64_t>(steps);
  }

  // the reply, in controller order and degrees
  const double* q = generator_.position();
  double v[kArmJoints];
  generator_.velocity(v);
  const double session_time = static_cast<double>(session_cycles_) * config_.cycle_time;
  egm::EgmHeader& h = tx_msg_.header;
  h.seqno = reply_seqno_;
  // tm: the reference's time on the controller's clock of this session (ms), so a receiver can
  // tell how far apart consecutive references are meant to be
  h.tm = static_cast<std::uint32_t>(std::llround(session_time * 1000.0));
  chain_to_egm(q, tx_msg_.planned.joints.joints.values, tx_msg_.planned.external_joints.joints.values[0]);
  if (config_.send_speed_ref)
    chain_to_egm(v, tx_msg_.speed_ref.joints.joints.values, tx_msg_.speed_ref.external_joints.joints.values[0]);
  if (!all_finite(q, kArmJoints) || !all_finite(v, kArmJoints)) {
    // unreachable with validated limits and finite feedback; never put NaN on the wire
    in_session_ = false;
    set_state(ChannelState::ERROR, StateReason::SEND_FAILED, seqno);
    return 0;
  }
  const std::size_t size = egm::encode(tx_msg_, tx_buf_, sizeof tx_buf_);
  if (size == 0 || !socket_.send_to(tx_buf_, size, dgram.source)) {
    ++c.send_errors;
    if (++consecutive_send_errors_ >= kSendErrorsForError) {
      in_session_ = false;
      set_state(ChannelState::ERROR, StateReason::SEND_FAILED, seqno);
    }
    return 0;
  }
  latency_.record(realtime_ns() - dgram.rx_realtime_ns);
  processing_.record(steady_ns() - read_ns);
  consecutive_send_errors_ = 0;
  ++c.replies;
  snap_.reply_seqno = reply_seqno_;
  ++reply_seqno_;

  monitor_.observe(session_time, q);
  for (int j = 0; j < kArmJoints; ++j) {
    snap_.max_velocity[j] = std::max(snap_.max_velocity[j], monitor_.max_velocity()[j]);
    snap_.max_acceleration[j] = std::max(snap_.max_acceleration[j], monitor_.max_acceleration()[j]);
  }
  std::copy(q, q + kArmJoints, snap_.commanded.begin());
  std::copy(v, v + kArmJoints, snap_.commanded_velocity.begin());
  snap_.session_time = session_time;
  return 1;
}

}  // namespace pliant
