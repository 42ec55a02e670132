#include "shape_scene.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {
namespace {
template <typename T>
std::shared_ptr<T> non_null(std::shared_ptr<T> p, const char* what) {
  if (!p) throw_invalid("ShapeScene: ", what, " is null");
  return p;
}
}  // namespace

ShapeScene::ShapeScene(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const TetMesh> mesh,
                       const Material& material, const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0,
                       const StaticsOptions& options)
    : robot_(non_null(std::move(robot), "robot")), mesh_(non_null(std::move(mesh), "mesh")), material_(material),
      gravity_(gravity), theta0_(theta0), theta_(theta0), options_(options),
      grips_(robot_, mesh_->num_nodes(), grip_stiffness) {
  material_.validate();
  PLIANT_CHECK_SIZE(theta0.size(), robot_->nq(), "ShapeScene: size of theta0");
  if (!theta0.allFinite()) throw_invalid("ShapeScene: theta0 is not finite");
  const VecX lo = robot_->lower_limits(), hi = robot_->upper_limits();
  for (Index k = 0; k < theta0.size(); ++k)
    if (theta0[k] < lo[k] || theta0[k] > hi[k])
      throw_invalid("ShapeScene: theta0[", k, "] = ", theta0[k], " is outside the limits of joint '",
                    robot_->coordinate_names()[static_cast<size_t>(k)], "' [", lo[k], ", ", hi[k], "]");
  x_ = flatten(mesh_->rest_positions());
}

void ShapeScene::add_grip(const std::string& name, int link, ConstRef<VecXi> nodes) {
  if (solver_) throw std::logic_error("ShapeScene.add_grip: grips are fixed once the scene was solved");
  MatX3 rest(nodes.size(), 3);
  for (Index k = 0; k < nodes.size(); ++k) {
    if (nodes[k] < 0 || nodes[k] >= mesh_->num_nodes())
      throw_out_of_range("ShapeScene.add_grip: node ", nodes[k], " outside [0, ", mesh_->num_nodes(), ")");
    rest.row(k) = mesh_->rest_positions().row(nodes[k]);
  }
  grips_.add_grip(name, link, nodes, rest, theta0_);
}

void ShapeScene::ensure_built() {
  if (solver_) return;
  if (grips_.grips().empty()) throw_invalid("ShapeScene: add at least one grip before solving");
  // built into locals and committed at the end, so a failure leaves the scene unbuilt
  auto problem = std::make_shared<StaticsProblem>(mesh_);
  auto elastic = std::make_shared<NeoHookeanEnergy>(mesh_, material_);
  auto gravity = std::make_shared<GravityEnergy>(*mesh_, material_.density, gravity_);
  problem->add_energy(elastic);
  problem->add_energy(gravity);
  problem->add_energy(grips_.springs());
  auto solver = std::make_unique<StaticsSolver>(problem, options_);
  problem_ = std::move(problem);
  elastic_ = std::move(elastic);
  gravity_energy_ = std::move(gravity);
  solver_ = std::move(solver);
  solver_->set_interrupt(interrupt_);
}

void ShapeScene::set_interrupt(std::function<bool()> interrupt) {
  interrupt_ = std::move(interrupt);
  if (solver_) solver_->set_interrupt(interrupt_);
}

StaticsSummary ShapeScene::solve(ConstRef<VecX> theta, bool continuation) {
  PLIANT_CHECK_SIZE(theta.size(), robot_->nq(), "ShapeScene.solve: size of theta");
  if (!theta.allFinite()) throw_invalid("ShapeScene.solve: theta contains NaN or infinity");
  ensure_built();
  const VecX theta_before = theta_, x_before = x_;
  StaticsSummary s = solve_from_state(theta);
  // a large step can leave Newton's basin: retry from the state we started from by
  // continuation, moving theta in 2, 4, ... equal steps
  // (an UNSTABLE equilibrium is not a convergence failure: smaller steps would find it again)
  for (int pieces = 2; continuation && !s.converged() && s.status != StaticsStatus::UNSTABLE &&
                       s.status != StaticsStatus::INTERRUPTED && solved_ && pieces <= kMaxContinuationPieces;
       pieces *= 2) {
    restore_state(theta_before, x_before);
    for (int k = 1; k <= pieces; ++k) {
      s = solve_from_state(theta_before + (theta - theta_before) * (static_cast<double>(k) / pieces));
      if (!s.converged()) break;
    }
  }
  if (!s.converged()) restore_state(theta_before, x_before);
  last_summary_ = s;
  return s;
}

StaticsSummary ShapeScene::solve_from_state(const VecX& theta) {
  grips_.set_theta(theta);
  StaticsSummary s = solver_->solve();
  ++statics_solves_;
  if (s.converged()) {
    theta_ = theta;
    x_ = solver_->positions();
    solved_ = true;
  } else {
    restore_state(theta_, x_);
  }
  return s;
}

void ShapeScene::set_state(ConstRef<VecX> theta, ConstRef<VecX> x) {
  PLIANT_CHECK_SIZE(theta.size(), robot_->nq(), "ShapeScene.set_state: size of theta");
  PLIANT_CHECK_SIZE(x.size(), 3 * mesh_->num_nodes(), "ShapeScene.set_state: size of x");
  if (!theta.allFinite()) throw_invalid("ShapeScene.set_state: theta is not finite");
  ensure_built();
  std::string why;
  if (!problem_->is_admissible(x, &why)) throw_invalid("ShapeScene.set_state: ", why);
  // nothing to do only if the solver, too, is still exactly there
  if (theta == theta_ && x == x_ && solver_->positions() == x_ && grips_.theta() == theta_) return;
  restore_state(theta, x);
  solved_ = true;
}

void ShapeScene::restore_state(const VecX& theta, const VecX& x) {
  theta_ = theta;
  x_ = x;
  grips_.set_theta(theta_);
  solver_->set_positions(as_positions(x_));
}

StaticsSummary ShapeScene::solve_reference() { return solve(theta0_); }

MatX ShapeScene::sensitivity() {
  if (!solved_) throw std::logic_error("ShapeScene.sensitivity: solve the scene first");
  if (!solver_->factorize_exact_hessian())
    throw std::runtime_error("ShapeScene.sensitivity: the Hessian at the solution is not positive definite");
  return solver_->solve_with_hessian(grips_.force_theta_jacobian());
}

VecX ShapeScene::adjoint(ConstRef<VecX> g) {
  PLIANT_CHECK_SIZE(g.size(), 3 * mesh_->num_nodes(), "ShapeScene.adjoint: size of g");
  if (!solved_) throw std::logic_error("ShapeScene.adjoint: solve the scene first");
  if (!solver_->factorize_exact_hessian())
    throw std::runtime_error("ShapeScene.adjoint: the Hessian at the solution is not positive definite");
  const VecX lambda = solver_->solve_with_hessian(g).col(0);
  return grips_.force_theta_jacobian_transpose_times(lambda);
}

MatX ShapeScene::finite_difference_sensitivity(double h) {
  if (!solved_) throw std::logic_error("ShapeScene.finite_difference_sensitivity: solve the scene first");
  if (!(h > 0.0)) throw_invalid("finite_difference_sensitivity: h must be positive");
  const VecX theta = theta_, x = x_;
  // every exit, normal or by exception, puts the scene and its solver back at (theta, x)
  struct Restore {
    ShapeScene& scene;
    const VecX& theta;
    const VecX& x;
    ~Restore() { scene.restore_state(theta, x); }
  } restore{*this, theta, x};
  MatX D(x.size(), theta.size());
  auto solve_at = [&](const VecX& t) {
    solver_->set_positions(as_positions(x));
    grips_.set_theta(t);
    const StaticsSummary s = solver_->solve();
    ++statics_solves_;
    if (!s.converged())
      throw std::runtime_error("finite_difference_sensitivity: a perturbed statics solve failed: " + s.brief_report());
    return VecX(solver_->positions());
  };
  for (Index k = 0; k < theta.size(); ++k) {
    VecX tp = theta, tm = theta;
    tp[k] += h;
    tm[k] -= h;
    const VecX xp = solve_at(tp);
    D.col(k) = (xp - solve_at(tm)) / (2 * h);
  }
  return D;
}

}  // namespace pliant
