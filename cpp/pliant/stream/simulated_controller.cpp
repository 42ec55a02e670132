#include <pliant/stream/simulated_controller.hpp>

#include <pliant/common/errors.hpp>

#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <random>
#include <stdexcept>

namespace pliant {
namespace {

constexpr int kFifo = 64;       // references queued per arm
constexpr int kOutQueue = 128;  // EgmRobot datagrams waiting for their (delayed) send time
constexpr std::size_t kPacket = 1024;

void check_probability(double p, const char* what) {
  if (!(p >= 0.0 && p <= 1.0)) throw_invalid(what, " must be a probability in [0, 1], got ", p);
}

struct Packet {
  std::uint8_t bytes[kPacket];
  std::size_t size = 0;
  std::int64_t release_ns = 0;
};

}  // namespace

struct SimulatedController::Random {
  std::mt19937_64 engine;
  std::uniform_real_distribution<double> uniform{0.0, 1.0};
  explicit Random(std::uint64_t seed) : engine(seed) {}
  bool chance(double p) { return p > 0.0 && uniform(engine) < p; }
};

struct SimulatedController::ArmState {
  Arm arm = Arm::LEFT;
  bool enabled = false;
  UdpSocket socket;
  Endpoint sensor;
  std::array<double, kArmJoints> q{}, ref{};
  std::uint32_t seqno = 0;
  std::int64_t epoch_ns = 0;
  bool restart_pending = false;
  std::int64_t restart_at_ns = 0;
  bool sensor_active = false;
  std::int64_t last_reference_ns = 0;
  std::int64_t last_tick_ns = 0;
  // references received and not yet consumed
  std::array<std::array<double, kArmJoints>, kFifo> fifo{};
  int fifo_head = 0, fifo_size = 0;
  // datagrams waiting to be sent, in order; plus one held back for reordering
  Packet out[kOutQueue];
  int out_head = 0, out_size = 0;
  std::int64_t last_release_ns = 0;
  Packet held;
  bool has_held = false;
  MotionMonitor monitor;
  bool have_tm = false;
  std::uint32_t last_tm = 0;
  egm::EgmRobot robot;
  egm::EgmSensor sensor_msg;
  std::uint8_t rx[egm::kMaxDatagram];
  SimArmStatus st;
};

void SimFaults::validate() const {
  check_probability(loss, "loss");
  check_probability(reply_loss, "reply_loss");
  check_probability(delay_probability, "delay_probability");
  check_probability(duplicate, "duplicate");
  check_probability(reorder, "reorder");
  check_probability(garbage, "garbage");
  if (!(delay >= 0.0 && delay <= 5.0)) throw_invalid("delay must be in [0, 5] s, got ", delay);
}

SimConfig SimConfig::defaults() {
  SimConfig c;
  c.left.sensor_port = 6511;
  c.right.sensor_port = 6512;
  c.left.initial = yumi_home_pose(Arm::LEFT);
  c.right.initial = yumi_home_pose(Arm::RIGHT);
  return c;
}

void SimConfig::validate() const {
  parse_ipv4(bind_address, "bind_address");
  parse_ipv4(sensor_address, "sensor_address");
  if (!enable_left && !enable_right) throw_invalid("enable at least one simulated arm");
  if (!(cycle_time >= 1e-3 && cycle_time <= 1.0)) throw_invalid("cycle_time must be in [0.001, 1] s, got ", cycle_time);
  if (!(time_constant > 0.0 && std::isfinite(time_constant)))
    throw_invalid("time_constant must be a positive number of seconds, got ", time_constant);
  if (!(comm_timeout >= 2.0 * cycle_time && std::isfinite(comm_timeout)))
    throw_invalid("comm_timeout must be at least two cycles, got ", comm_timeout);
  faults.validate();
  if (realtime_priority < 0 || realtime_priority > 99)
    throw_invalid("realtime_priority must be in 0..99, got ", realtime_priority);
  const ArmLimits& lim = yumi_limits();
  for (const SimArmConfig* a : {&left, &right})
    for (int j = 0; j < kArmJoints; ++j)
      if (!(a->initial[j] >= lim.lower[j] && a->initial[j] <= lim.upper[j]))
        throw_invalid("initial position of the ", a == &left ? "left" : "right", " arm, chain joint ", j + 1, " (",
                      a->initial[j], " rad) lies outside the YuMi limits");
}

SimulatedController::SimulatedController(const SimConfig& config) : config_(config) {
  config_.validate();
  faults_ = config_.faults;
  random_ = std::make_unique<Random>(config_.seed);
  const std::uint32_t bind = parse_ipv4(config_.bind_address, "bind_address");
  const std::uint32_t sensor = parse_ipv4(config_.sensor_address, "sensor_address");
  for (int a = 0; a < 2; ++a) {
    const SimArmConfig& ac = a == 0 ? config_.left : config_.right;
    auto s = std::make_unique<ArmState>();
    s->arm = static_cast<Arm>(a);
    s->enabled = a == 0 ? config_.enable_left : config_.enable_right;
    s->q = s->ref = ac.initial;
    s->sensor = Endpoint{sensor, ac.sensor_port};
    if (s->enabled) s->socket.open(bind, ac.port);
    s->st.enabled = s->enabled;
    s->st.joints = s->st.reference = ac.initial;
    status_.arms[a] = s->st;
    arms_[a] = std::move(s);
  }
}

SimulatedController::~SimulatedController() { stop(); }

std::uint16_t SimulatedController::port(Arm arm) const { return arms_[static_cast<int>(arm)]->socket.local_port(); }

void SimulatedController::set_sensor_port(Arm arm, std::uint16_t port) {
  if (running_.load()) throw std::logic_error("set_sensor_port: stop the simulated controller first");
  arms_[static_cast<int>(arm)]->sensor.port = port;
  (arm == Arm::LEFT ? config_.left : config_.right).sensor_port = port;
}

void SimulatedController::start() {
  if (running_.load()) return;
  const std::int64_t now = steady_ns();
  for (auto& a : arms_) {
    a->seqno = 0;
    a->epoch_ns = now;
    a->sensor_active = false;
  }
  stop_requested_.store(false);
  running_.store(true);
  thread_ = std::thread([this] { run(); });
}

void SimulatedController::stop() noexcept {
  if (thread_.joinable()) {
    stop_requested_.store(true);
    thread_.join();
  }
  running_.store(false);
}

void SimulatedController::set_faults(const SimFaults& faults) {
  faults.validate();
  std::lock_guard<std::mutex> lock(mutex_);
  faults_ = faults;
}

void SimulatedController::restart(Arm arm, double pause) {
  if (!(pause >= 0.0 && pause <= 60.0)) throw_invalid("pause must be in [0, 60] s, got ", pause);
  std::lock_guard<std::mutex> lock(mutex_);
  restart_pause_[static_cast<int>(arm)] = pause;
}

SimStatus SimulatedController::status() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return status_;
}

void SimulatedController::run() noexcept {
  const auto period = static_cast<std::int64_t>(std::llround(config_.cycle_time * 1e9));
  std::int64_t next = steady_ns() + period;
  SimStatus local;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    local = status_;
  }
  if (config_.realtime_priority > 0) {
    sched_param sp{};
    sp.sched_priority = config_.realtime_priority;
    local.realtime = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
  }
  while (!stop_requested_.load(std::memory_order_relaxed)) {
    timespec ts{static_cast<time_t>(next / 1000000000), static_cast<long>(next % 1000000000)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
    const std::int64_t now = steady_ns();
    const std::int64_t late = now - next;
    ++local.ticks;
    if (late > period / 2) ++local.late_ticks;
    local.max_lateness = std::max(local.max_lateness, static_cast<double>(late) * 1e-9);

    SimFaults faults;
    double pause[2];
    {
      std::lock_guard<std::mutex> lock(mutex_);
      faults = faults_;
      pause[0] = restart_pause_[0];
      pause[1] = restart_pause_[1];
      restart_pause_[0] = restart_pause_[1] = -1.0;
    }
    active_faults_ = faults;
    for (int i = 0; i < 2; ++i) {
      ArmState& a = *arms_[i];
      if (!a.enabled) continue;
      if (pause[i] >= 0.0) {
        a.restart_pending = true;
        a.restart_at_ns = now + static_cast<std::int64_t>(pause[i] * 1e9);
      }
      tick(a, now);
    }

    local.cpu_seconds = thread_cpu_seconds();
    for (int i = 0; i < 2; ++i) local.arms[i] = arms_[i]->st;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      status_ = local;
    }
    next += period;
    // after a long stall (debugger, overloaded machine) resume the cadence instead of bursting
    if (steady_ns() - next > 10 * period) next = steady_ns() + period;
  }
}

void SimulatedController::tick(ArmState& a, std::int64_t now) noexcept {
  Random& rnd = *random_;
  const SimFaults& f = active_faults_;
  const ArmLimits& lim = yumi_limits();
  const double dt = config_.cycle_time;
  SimArmStatus& st = a.st;
  ++st.ticks;

  if (a.restart_pending && now >= a.restart_at_ns) {
    // controller restart: seqno back to 0, a new epoch, hold where the arm is
    a.restart_pending = false;
    a.seqno = 0;
    a.epoch_ns = now;
    a.ref = a.q;
    a.fifo_size = 0;
    a.out_size = 0;
    a.has_held = false;
    a.sensor_active = false;
    ++st.restarts;
  }
  const bool silent = a.restart_pending;

  // 1. replies queued since the last cycle
  Datagram d{};
  while (a.socket.receive(a.rx, sizeof a.rx, d)) {
    if (!(d.source == a.sensor)) {
      ++st.foreign;
      continue;
    }
    if (d.truncated || egm::decode(a.rx, d.size, a.sensor_msg) != egm::DecodeStatus::OK) {
      ++st.malformed;
      continue;
    }
    if (rnd.chance(f.reply_loss)) {
      ++st.reply_dropped;
      continue;
    }
    const egm::EgmSensor& m = a.sensor_msg;
    const egm::EgmPlanned& p = m.planned;
    bool ok = m.has_planned && p.has_joints && p.joints.joints.count == 6 && p.has_external_joints &&
              p.external_joints.joints.count >= 1;
    for (int j = 0; ok && j < 6; ++j) ok = std::isfinite(p.joints.joints.values[j]);
    if (ok) ok = std::isfinite(p.external_joints.joints.values[0]);
    if (!ok) {
      ++st.bad_references;
      continue;
    }
    std::array<double, kArmJoints> r;
    egm_to_chain(p.joints.joints.values, p.external_joints.joints.values[0], r.data());
    for (int j = 0; j < kArmJoints; ++j)
      if (r[j] < lim.lower[j] - 1e-9 || r[j] > lim.upper[j] + 1e-9) {
        ++st.limit_violations;
        break;
      }
    // the streamer's tm is its controller-time stamp: a new reply session restarts it
    const std::uint32_t tm = m.header.tm;
    if ((m.header.has_seqno && m.header.seqno == 0) || (a.have_tm && tm < a.last_tm)) {
      a.monitor.reset();
      ++st.sensor_sessions;
    }
    a.have_tm = true;
    a.last_tm = tm;
    a.monitor.observe(static_cast<double>(tm) * 1e-3, r.data());
    for (int j = 0; j < kArmJoints; ++j) {
      st.max_velocity[j] = std::max(st.max_velocity[j], a.monitor.max_velocity()[j]);
      st.max_acceleration[j] = std::max(st.max_acceleration[j], a.monitor.max_acceleration()[j]);
    }
    st.monitor_samples = a.monitor.samples();
    st.reference_min = a.monitor.min_position();
    st.reference_max = a.monitor.max_position();
    if (a.fifo_size == kFifo) {
      a.fifo_head = (a.fifo_head + 1) % kFifo;
      --a.fifo_size;
      ++st.queue_overflow;
    }
    a.fifo[(a.fifo_head + a.fifo_size) % kFifo] = r;
    ++a.fifo_size;
    ++st.received;
    st.max_queue_depth = std::max(st.max_queue_depth, a.fifo_size);
  }

  // 2. the controller consumes at most one queued reference per cycle
  if (!silent) {
    if (a.fifo_size > 0) {
      a.ref = a.fifo[a.fifo_head];
      a.fifo_head = (a.fifo_head + 1) % kFifo;
      --a.fifo_size;
      ++st.consumed;
      a.sensor_active = true;
      a.last_reference_ns = now;
    } else if (a.sensor_active) {
      if (now - a.last_reference_ns > static_cast<std::int64_t>(config_.comm_timeout * 1e9)) {
        a.sensor_active = false;  // what RAPID reports as ERR_UDPUC_COMM
        ++st.comm_timeouts;
      } else if (now - a.last_tick_ns < static_cast<std::int64_t>(config_.cycle_time * 0.5e9)) {
        // this cycle runs right after the previous one (catching up after a stall of this
        // thread): no sensor could have answered in between
        ++st.catch_up_cycles;
      } else {
        ++st.missed_cycles;
      }
    }
  }

  a.last_tick_ns = now;

  // 3. first-order lag toward the reference within ABB's limits
  const double alpha = 1.0 - std::exp(-dt / config_.time_constant);
  double max_ratio = 0.0;
  bool converged = true;
  for (int j = 0; j < kArmJoints; ++j) {
    const double vmax_step = lim.max_velocity[j] * dt;
    const double dq = std::clamp(alpha * (a.ref[j] - a.q[j]), -vmax_step, vmax_step);
    a.q[j] = std::clamp(a.q[j] + dq, lim.lower[j], lim.upper[j]);
    max_ratio = std::max(max_ratio, std::abs(dq) / vmax_step);
    converged = converged && std::abs(a.ref[j] - a.q[j]) < 0.5 * kRadPerDeg;
  }
  st.joints = a.q;
  st.reference = a.ref;
  st.sensor_active = a.sensor_active;

  // 4. this cycle's EgmRobot
  if (!silent) {
    egm::EgmRobot& r = a.robot;
    r = egm::EgmRobot{};
    r.has_header = true;
    r.header.has_seqno = r.header.has_tm = r.header.has_mtype = true;
    r.header.seqno = a.seqno;
    r.header.tm = static_cast<std::uint32_t>((now - a.epoch_ns) / 1000000);
    r.header.mtype = egm::MessageType::MSGTYPE_DATA;
    const std::int64_t wall = realtime_ns();
    for (egm::EgmJointSpace* js : {&r.feed_back, &r.planned}) {
      const auto& src = js == &r.feed_back ? a.q : a.ref;
      js->has_joints = js->has_external_joints = js->has_time = true;
      js->joints.joints.count = 6;
      js->external_joints.joints.count = 1;
      chain_to_egm(src.data(), js->joints.joints.values, js->external_joints.joints.values[0]);
      js->time.set(static_cast<std::uint64_t>(wall / 1000000000), static_cast<std::uint64_t>((wall / 1000) % 1000000));
    }
    r.has_feed_back = r.has_planned = true;
    r.has_motor_state = r.motor_state.has_state = true;
    r.motor_state.state = egm::MotorState::MOTORS_ON;
    r.has_mci_state = r.mci_state.has_state = true;
    r.mci_state.state = egm::MciState::MCI_RUNNING;
    r.has_mci_convergence_met = true;
    r.mci_convergence_met = converged;
    r.has_rapid_exec_state = r.rapid_exec_state.has_state = true;
    r.rapid_exec_state.state = egm::RapidExecState::RAPID_RUNNING;
    r.has_utilization_rate = true;
    r.utilization_rate = 100.0 * max_ratio;
    ++a.seqno;

    Packet p;
    p.size = egm::encode(r, p.bytes, sizeof p.bytes);
    if (p.size > 0) {
      auto enqueue = [&](const Packet& pk) {
        if (a.out_size == kOutQueue) {
          ++st.dropped;
          return;
        }
        a.out[(a.out_head + a.out_size) % kOutQueue] = pk;
        ++a.out_size;
      };
      if (rnd.chance(f.loss)) {
        ++st.dropped;
      } else {
        std::int64_t release = now;
        if (rnd.chance(f.delay_probability)) {
          release += static_cast<std::int64_t>(f.delay * 1e9);
          ++st.delayed;
        }
        // a held-back datagram stalls the ones behind it, like a congested link
        release = std::max(release, a.last_release_ns);
        a.last_release_ns = release;
        p.release_ns = release;
        if (a.has_held) {
          enqueue(p);
          a.held.release_ns = release;
          enqueue(a.held);
          a.has_held = false;
          ++st.reordered;
        } else if (rnd.chance(f.reorder)) {
          a.held = p;
          a.has_held = true;
        } else {
          enqueue(p);
        }
        if (rnd.chance(f.duplicate)) {
          enqueue(p);
          ++st.duplicated;
        }
      }
    }
  }

  // garbage from the controller's own port: random bytes, or an EgmRobot cut short
  if (!silent && rnd.chance(f.garbage)) {
    Packet g;
    if (rnd.chance(0.5)) {
      g.size = 1 + static_cast<std::size_t>(rnd.uniform(rnd.engine) * 200.0);
      for (std::size_t i = 0; i < g.size; ++i) g.bytes[i] = static_cast<std::uint8_t>(rnd.engine());
    } else {
      const std::size_t n = egm::encode(a.robot, g.bytes, sizeof g.bytes);
      g.size = n > 2 ? n - 1 - static_cast<std::size_t>(rnd.uniform(rnd.engine) * static_cast<double>(n / 2)) : 0;
    }
    if (g.size > 0 && a.socket.send_to(g.bytes, g.size, a.sensor)) ++st.garbage_sent;
  }

  // 5. send what is due
  while (a.out_size > 0 && a.out[a.out_head].release_ns <= now) {
    const Packet& pk = a.out[a.out_head];
    if (a.socket.send_to(pk.bytes, pk.size, a.sensor)) ++st.sent;
    a.out_head = (a.out_head + 1) % kOutQueue;
    --a.out_size;
  }
  st.seqno = a.seqno;
}

}  // namespace pliant
