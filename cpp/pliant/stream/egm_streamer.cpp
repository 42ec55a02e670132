#include <pliant/stream/egm_streamer.hpp>

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

EgmStreamer::EgmStreamer(const StreamerConfig& config) {
  if (!config.enable_left && !config.enable_right) throw_invalid("enable at least one arm");
  ChannelConfig left = config.left, right = config.right;
  left.arm = Arm::LEFT;
  right.arm = Arm::RIGHT;
  if (config.enable_left && config.enable_right && left.port != 0 && left.port == right.port &&
      left.bind_address == right.bind_address)
    throw_invalid("the two arms need different ports, both are ", left.port);
  if (config.enable_left) channels_[0] = std::make_unique<EgmChannel>(left);
  if (config.enable_right) channels_[1] = std::make_unique<EgmChannel>(right);
}

EgmStreamer::~EgmStreamer() { stop(); }

void EgmStreamer::start() {
  try {
    for (auto& c : channels_)
      if (c) c->open();
    for (auto& c : channels_)
      if (c) c->start();
  } catch (...) {
    stop();
    throw;
  }
}

void EgmStreamer::stop() noexcept {
  for (auto& c : channels_)
    if (c) c->stop();
}

bool EgmStreamer::running() const noexcept {
  for (const auto& c : channels_)
    if (c && c->running()) return true;
  return false;
}

int EgmStreamer::set_target(const double* theta14) {
  for (int i = 0; i < kYumiJoints; ++i)
    if (!std::isfinite(theta14[i]))
      throw_invalid("theta[", i, "] (", i < kArmJoints ? "left" : "right", " arm, chain joint ", i % kArmJoints + 1,
                    ") is ", theta14[i], ": targets must be finite (nothing was sent)");
  int clamped = 0;
  for (int a = 0; a < 2; ++a)
    if (channels_[a]) clamped += channels_[a]->set_target(theta14 + a * kArmJoints);
  return clamped;
}

int EgmStreamer::set_arm_target(Arm arm, const double* theta7) { return channel(arm).set_target(theta7); }

void EgmStreamer::clear_target() noexcept {
  for (auto& c : channels_)
    if (c) c->clear_target();
}

EgmChannel& EgmStreamer::channel(Arm arm) {
  const int a = static_cast<int>(arm);
  if (a < 0 || a > 1 || !channels_[a]) throw_invalid("the ", a == 0 ? "left" : "right", " arm is not enabled");
  return *channels_[a];
}

const EgmChannel& EgmStreamer::channel(Arm arm) const { return const_cast<EgmStreamer*>(this)->channel(arm); }

}  // namespace pliant
