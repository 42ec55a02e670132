#include "path_runner.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>

namespace pliant {

PathRunner::PathRunner(const JointPath& path, ShapeScene& scene, double piece, double route_spacing)
    : path_(path), scene_(scene), piece_(piece), spacing_(route_spacing), route_{path.position()} {
  if (!(piece > 0.0)) throw_invalid("PathRunner: piece must be positive, got ", piece);
  if (!(route_spacing > 0.0)) throw_invalid("PathRunner: route_spacing must be positive, got ", route_spacing);
  sample_velocity_ = path_.velocity();
}

void PathRunner::head_for(const VecX& goal) {
  route_.assign(1, goal);
  at_ = 0;
  stop_first_ = false;
  holding_ = false;
}

void PathRunner::follow_route(std::vector<VecX> route, bool stop_first) {
  if (route.empty()) throw_invalid("PathRunner.follow_route: the route is empty");
  route_ = std::move(route);
  at_ = 0;
  stop_first_ = stop_first;
  holding_ = false;
}

void PathRunner::step_cycle(Cycles& out) {
  // the next route point once this one is passed (or, for a first stop, reached at rest)
  const auto passed = [&] {
    if (at_ == 0 && stop_first_) return path_.arrived(route_[0]);
    return (path_.position() - route_[at_]).cwiseAbs().maxCoeff() < 0.5 * spacing_;
  };
  while (at_ + 1 < route_.size() && passed()) ++at_;
  path_.advance(route_[at_], 1);
  ++cycles_;
  const double moved = (path_.position() - scene_.theta()).cwiseAbs().maxCoeff();
  if (!holding_ && (moved >= piece_ || (moved > 0.0 && path_.at_rest()))) {
    const PathStepSummary st = scene_.follow(path_.position(), piece_);
    ++out.solves;
    out.reached = out.reached && st.reached;
    if (!st.reached) {  // hold: back to where the object was last solved (it may be partway)
      route_.assign(1, scene_.theta());
      at_ = 0;
      stop_first_ = false;
      holding_ = true;
    }
    out.max_correction = std::max(out.max_correction, st.max_correction);
    sample_cycle_ = cycles_;
    sample_velocity_ = path_.velocity();
  } else if (moved == 0.0 && path_.at_rest()) {
    holding_ = false;         // back where the object was solved: consistent again
    sample_cycle_ = cycles_;  // resting where the object was solved: a sample of now
    sample_velocity_.setZero(path_.position().size());
  }
}

}  // namespace pliant
