#include "shape_scene.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace pliant {

namespace {
// Chord steps per continuation piece (see StaticsOptions::chord_steps).
constexpr int kFollowChordSteps = 10;

// Central differences of y(p): column k is (y(p + s_k e_k) - y(p - s_k e_k)) / 2 s_k.
template <class Function>
MatX central_differences(const VecX& p, const VecX& steps, const Function& y) {
  MatX D;
  for (Index k = 0; k < p.size(); ++k) {
    VecX plus = p, minus = p;
    plus[k] += steps[k];
    minus[k] -= steps[k];
    const VecX yp = y(plus);
    const VecX ym = y(minus);
    if (k == 0) D.resize(yp.size(), p.size());
    D.col(k) = (yp - ym) / (2 * steps[k]);
  }
  return D;
}

std::vector<double> densities(const std::vector<Material>& materials) {
  std::vector<double> rho;
  for (const Material& m : materials) rho.push_back(m.density);
  return rho;
}

template <typename T>
std::shared_ptr<T> non_null(std::shared_ptr<T> p, const char* what) {
  if (!p) throw_invalid("ShapeScene: ", what, " is null");
  return p;
}
}  // namespace

ShapeScene::ShapeScene(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const TetMesh> mesh,
                       const Material& material, const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0,
                       const StaticsOptions& options)
    : ShapeScene(std::move(robot), mesh,
                 std::vector<Material>(static_cast<size_t>(non_null(mesh, "mesh")->num_regions()), material), gravity,
                 grip_stiffness, theta0, options) {}

ShapeScene::ShapeScene(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const TetMesh> mesh,
                       std::vector<Material> materials, const Vec3& gravity, double grip_stiffness,
                       ConstRef<VecX> theta0, const StaticsOptions& options)
    : robot_(non_null(std::move(robot), "robot")), mesh_(non_null(std::move(mesh), "mesh")),
      materials_(std::move(materials)), gravity_(gravity), theta0_(theta0), theta_(theta0), options_(options),
      grips_(robot_, mesh_->num_nodes(), grip_stiffness) {
  PLIANT_CHECK_SIZE(static_cast<Index>(materials_.size()), mesh_->num_regions(),
                    "ShapeScene: number of materials (one per region of the mesh)");
  for (const Material& m : materials_) m.validate();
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
  auto elastic = std::make_shared<NeoHookeanEnergy>(mesh_, materials_);
  auto gravity = std::make_shared<GravityEnergy>(*mesh_, densities(materials_), gravity_);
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

StaticsSummary ShapeScene::solve_trial(ConstRef<VecX> theta, const PathExpansion* expansion) {
  ensure_built();
  struct Defer {  // for this solve only, whatever it throws
    ShapeScene& scene;
    Defer(ShapeScene& s, const PathExpansion* expansion) : scene(s) {
      scene.solver_->set_defer_final_factorization(true);
      scene.trial_expansion_ = expansion;
    }
    ~Defer() {
      scene.solver_->set_defer_final_factorization(false);
      scene.trial_expansion_ = nullptr;
    }
  } defer{*this, expansion};
  return solve(theta, false);
}

bool ShapeScene::expansion_serves(const VecX& dtheta) const {
  // within 1 % of the step it was computed along: the cross term ~1 % of the second-order term
  constexpr double kSameStep = 0.01;
  const PathExpansion* e = trial_expansion_;
  return e != nullptr && e->theta.size() == theta_.size() && e->theta == theta_ && e->dtheta.size() == dtheta.size() &&
         e->acceleration.size() == x_.size() && e->acceleration.allFinite() &&
         (dtheta - e->dtheta).norm() <= kSameStep * e->dtheta.norm();
}

bool ShapeScene::check_stable(bool adopt) {
  if (!solved_) throw std::logic_error("ShapeScene.check_stable: solve the scene first");
  if (adopt && solver_->accepts_adopted() && solver_->adopt_factorization()) return true;
  return solver_->factorize_exact_hessian();
}

StaticsSummary ShapeScene::solve_from_state(const VecX& theta) {
  // First-order start x + (dx/dtheta) dtheta when the exact factorization at the current
  // equilibrium is still held (the optimizers' Jacobians leave it there): one back-substitution
  // that saves Newton about one iteration, i.e. one factorization, per solve.
  VecX predicted;
  if (solved_ && theta != theta_ && solver_->has_exact_factorization() && grips_.theta() == theta_ &&
      solver_->positions() == x_) {
    predicted = predicted_equilibrium(theta);
    if (!predicted.allFinite()) predicted.resize(0);  // an inverted one the solver refuses (INVALID_START), below
  }
  grips_.set_theta(theta);
  StaticsSummary s = predicted.size() > 0 ? solver_->solve(as_positions(predicted)) : solver_->solve();
  if (!s.converged() && predicted.size() > 0 && s.status != StaticsStatus::INTERRUPTED) {
    solver_->set_positions(as_positions(x_));  // the prediction misled Newton or was refused: start where we are
    s = solver_->solve();
  }
  keep_if_converged(theta, s);
  return s;
}

void ShapeScene::keep_if_converged(const VecX& theta, const StaticsSummary& s) {
  ++statics_solves_;
  if (s.converged()) {
    theta_ = theta;
    x_ = solver_->positions();
    solved_ = true;
    remember_solver_gradient();
  } else {
    restore_state(theta_, x_);  // the solver and the grips back where the scene was
  }
}

VecX ShapeScene::predicted_equilibrium(const VecX& theta) {
  if (solver_->options().prediction_order >= 2) {  // the solver's options: set_options changes them
    try {
      EquilibriumPath path;
      const VecX dtheta = theta - theta_;
      if (expansion_serves(dtheta)) {  // offered (solve_trial), once: it was computed for this trial
        path.velocity = remembered_velocity(dtheta);
        path.acceleration = trial_expansion_->acceleration;
        trial_expansion_ = nullptr;
      } else {
        path = path_derivatives(dtheta);
      }
      // where the quadratic term outgrows the linear one the expansion says little: first order
      const VecX bend = 0.5 * path.acceleration;
      return bend.norm() <= path.velocity.norm() ? VecX(x_ + path.velocity + bend) : VecX(x_ + path.velocity);
    } catch (const std::runtime_error&) {
      // every probe along dtheta inverts an element: the first-order start, checked by the caller
    }
  }
  return first_order_prediction(theta);
}

VecX ShapeScene::first_order_prediction(const VecX& theta) const { return x_ + equilibrium_velocity(theta - theta_); }

VecX ShapeScene::remembered_velocity(const VecX& dtheta) {
  const StateCache& here = at_state();
  return here.sensitivity_usable(solver_->factorization_adopted()) ? VecX(here.sensitivity * dtheta)
                                                                   : equilibrium_velocity(dtheta);
}

VecX ShapeScene::equilibrium_velocity(const VecX& dtheta) const {
  // dx = H^-1 dF/dtheta dtheta with the factorization held at the current state
  return solver_->solve_with_hessian(grips_.force_theta_jacobian() * dtheta).col(0);
}

void ShapeScene::require_factorization(const char* who) {
  if (!solver_->factorize_exact_hessian())
    throw std::runtime_error(std::string(who) + ": the Hessian at the solution is not positive definite");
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

StaticsSummary ShapeScene::solve_from_guess(ConstRef<VecX> theta, ConstRef<VecX> x_guess) {
  PLIANT_CHECK_SIZE(theta.size(), robot_->nq(), "ShapeScene.solve_from_guess: size of theta");
  PLIANT_CHECK_SIZE(x_guess.size(), 3 * mesh_->num_nodes(), "ShapeScene.solve_from_guess: size of x_guess");
  if (!theta.allFinite()) throw_invalid("ShapeScene.solve_from_guess: theta contains NaN or infinity");
  if (!x_guess.allFinite()) throw_invalid("ShapeScene.solve_from_guess: x_guess contains NaN or infinity");
  ensure_built();
  std::string why;
  if (!problem_->is_admissible(x_guess, &why)) throw_invalid("ShapeScene.solve_from_guess: ", why);
  grips_.set_theta(theta);
  const StaticsSummary s = solver_->solve(as_positions(x_guess));
  keep_if_converged(theta, s);
  last_summary_ = s;
  return s;
}

PathStepSummary ShapeScene::follow(ConstRef<VecX> theta, double max_piece) {
  PLIANT_CHECK_SIZE(theta.size(), robot_->nq(), "ShapeScene.follow: size of theta");
  if (!theta.allFinite()) throw_invalid("ShapeScene.follow: theta contains NaN or infinity");
  if (!(max_piece > 0.0)) throw_invalid("ShapeScene.follow: max_piece must be positive, got ", max_piece);
  if (!solved_) throw std::logic_error("ShapeScene.follow: solve the scene first");
  ensure_built();
  // each piece starts next to the last equilibrium: chord steps with its factorization pay here,
  // and not preconditioned steps, which along a path through buckling can land on another branch
  struct ChordSteps {
    StaticsSolver& solver;
    StaticsOptions saved;
    explicit ChordSteps(StaticsSolver& s) : solver(s), saved(s.options()) {
      StaticsOptions o = saved;
      if (o.chord_steps == 0) o.chord_steps = kFollowChordSteps;
      o.krylov_iterations = 0;
      solver.set_options(o);
    }
    ~ChordSteps() { solver.set_options(saved); }
  } chord{*solver_};
  PathStepSummary out;
  const VecX start = theta_;
  const VecX delta = theta - start;
  const double longest = delta.cwiseAbs().maxCoeff();
  const int pieces = std::max(1, static_cast<int>(std::ceil(longest / max_piece)));
  if (longest == 0.0) {
    out.reached = true;
    out.statics = last_summary_;
    return out;
  }
  for (int k = 1; k <= pieces; ++k) {
    const VecX t = k == pieces ? VecX(theta) : VecX(start + delta * (static_cast<double>(k) / pieces));
    const VecX predicted = solver_->factorize_exact_hessian() ? first_order_prediction(t) : x_;
    const VecX theta_before = theta_, x_before = x_;
    grips_.set_theta(t);
    StaticsSummary s;
    if (problem_->is_admissible(predicted, nullptr)) {
      s = solver_->solve(as_positions(predicted));
      ++statics_solves_;
    } else {
      s.status = StaticsStatus::INVALID_START;
    }
    if (s.converged()) {
      theta_ = t;
      x_ = solver_->positions();
      remember_solver_gradient();
    } else {
      restore_state(theta_before, x_before);
      s = solve(t, true);  // from the last state, by continuation
      if (!s.converged()) {
        out.statics = s;
        out.pieces = k - 1;
        return out;
      }
    }
    out.max_correction = std::max(out.max_correction, max_node_distance(x_, predicted));
    out.statics = s;
    out.pieces = k;
  }
  last_summary_ = out.statics;
  out.reached = true;
  return out;
}

VecX ShapeScene::dof_masses() {
  ensure_built();
  const VecX& m = gravity_energy_->nodal_masses();
  VecX out(3 * m.size());
  for (Index i = 0; i < m.size(); ++i) out.segment<3>(3 * i).setConstant(m[i]);
  return out;
}

ModeAnalysis ShapeScene::lowest_modes(const ModeOptions& options) {
  if (!solved_) throw std::logic_error("ShapeScene.lowest_modes: solve the scene first");
  return pliant::lowest_modes(*solver_, dof_masses(), options);
}

double ShapeScene::stability_margin() {
  const ModeAnalysis a = lowest_modes();
  return a.positive_definite && a.eigenvalues.size() > 0 ? a.eigenvalues[0] : 0.0;
}

std::vector<Equilibrium> ShapeScene::find_equilibria(int modes, const std::vector<double>& amplitudes, double distinct) {
  if (modes < 1) throw_invalid("ShapeScene.find_equilibria: modes must be >= 1, got ", modes);
  for (double a : amplitudes)
    if (!(a > 0.0) || !std::isfinite(a))
      throw_invalid("ShapeScene.find_equilibria: amplitudes must be positive lengths (m), got ", a);
  if (!(distinct > 0.0)) throw_invalid("ShapeScene.find_equilibria: distinct must be positive, got ", distinct);
  if (!solved_) throw std::logic_error("ShapeScene.find_equilibria: solve the scene first");
  ensure_built();
  const VecX theta = theta_, x = x_;
  const RestoreOnExit restore{*this, theta, x};

  std::vector<Equilibrium> found;
  ModeOptions mo;
  mo.count = modes;
  mo.max_iterations = std::max(60, 4 * modes);
  const ModeAnalysis here = lowest_modes(mo);
  found.push_back({x, problem_->value(x), here.eigenvalues.size() > 0 ? here.eigenvalues[0] : 0.0});
  for (Index i = 0; i < here.modes.cols(); ++i) {
    VecX v = here.modes.col(i);
    const double vmax = as_positions(v).rowwise().norm().maxCoeff();
    if (!(vmax > 0.0)) continue;
    v /= vmax;
    for (double a : amplitudes)
      for (double sign : {1.0, -1.0}) {
        VecX start = x + sign * a * v;
        if (!problem_->is_admissible(start, nullptr)) continue;
        grips_.set_theta(theta);
        const StaticsSummary s = solver_->solve(as_positions(start));
        ++statics_solves_;
        if (!s.converged()) continue;
        const VecX xe = solver_->positions();
        bool is_new = true;
        for (const Equilibrium& e : found) is_new = is_new && max_node_distance(e.x, xe) > distinct;
        if (!is_new) continue;
        const double margin = stability_margin();
        found.push_back({xe, s.energy, margin});
      }
  }
  return found;
}

void ShapeScene::claim(const void* owner, const char* who) {
  const void* expected = nullptr;
  if (owner_.compare_exchange_strong(expected, owner)) {
    owner_name_ = who;
    return;
  }
  if (expected == owner) return;
  throw std::runtime_error(std::string("ShapeScene: already driven by a running ") + owner_name_ +
                           "; stop it before starting another (or give the new one a scene of its own)");
}

void ShapeScene::release(const void* owner) noexcept {
  const void* expected = owner;
  owner_.compare_exchange_strong(expected, nullptr);
}

void ShapeScene::check_not_claimed(const char* call) const {
  if (claimed())
    throw std::runtime_error(std::string("ShapeScene.") + call + ": a running " + owner_name_ +
                             " drives this scene from its thread; stop it first, or work on a scene of your own (build another, "
                             "e.g. pliant.scenes.yumi_bar())");
}

std::unique_ptr<ShapeScene> ShapeScene::twin() const {
  auto t = std::make_unique<ShapeScene>(robot_, mesh_, materials_, gravity_, grips_.stiffness(), theta0_, options_);
  for (const Grip& g : grips_.grips()) t->add_grip(g.name, g.link, g.nodes);
  for (size_t e = 0; e < grips_.grips().size(); ++e) t->grips_.set_offset(static_cast<Index>(e), grips_.grips()[e].offset);
  if (solved_) t->set_state(theta_, x_);
  return t;
}

MatX ShapeScene::sensitivity() {
  if (!solved_) throw std::logic_error("ShapeScene.sensitivity: solve the scene first");
  require_factorization("ShapeScene.sensitivity");
  StateCache& here = at_state();
  // one made with an adopted factorization is not the exact one a user asks for after the run
  if (!here.sensitivity_usable(solver_->factorization_adopted())) {
    here.sensitivity = solver_->solve_with_hessian(grips_.force_theta_jacobian());
    here.sensitivity_adopted = solver_->factorization_adopted();
  }
  return here.sensitivity;
}

ShapeScene::StateCache& ShapeScene::at_state() {
  auto same = [](const auto& a, const auto& b) { return a.rows() == b.rows() && a.cols() == b.cols() && a == b; };
  const std::uint64_t revision = problem_->hessian_revision();
  const MatX3& targets = grips_.springs()->targets();
  if (cache_.parameters != parameters_revision_ || cache_.hessian_revision != revision ||
      cache_.pattern != problem_->pattern_version() || !same(cache_.theta, theta_) || !same(cache_.x, x_) ||
      !same(cache_.targets, targets) || !same(cache_.fixed, solver_->fixed_nodes())) {
    cache_.theta = theta_;
    cache_.x = x_;
    cache_.targets = targets;
    cache_.fixed = solver_->fixed_nodes();
    cache_.hessian_revision = revision;
    cache_.pattern = problem_->pattern_version();
    cache_.parameters = parameters_revision_;
    cache_.gradient.resize(0);
    cache_.sensitivity.resize(0, 0);
  }
  return cache_;
}

void ShapeScene::remember_solver_gradient() {
  if (solver_->last_gradient().size() == x_.size() && solver_->positions() == x_ && grips_.theta() == theta_)
    at_state().gradient = solver_->last_gradient();
}

VecX ShapeScene::adjoint(ConstRef<VecX> g) {
  PLIANT_CHECK_SIZE(g.size(), 3 * mesh_->num_nodes(), "ShapeScene.adjoint: size of g");
  if (!solved_) throw std::logic_error("ShapeScene.adjoint: solve the scene first");
  require_factorization("ShapeScene.adjoint");
  const VecX lambda = solver_->solve_with_hessian(g).col(0);
  return grips_.force_theta_jacobian_transpose_times(lambda);
}

EquilibriumPath ShapeScene::path_derivatives(ConstRef<VecX> dtheta, double h) {
  PLIANT_CHECK_SIZE(dtheta.size(), robot_->nq(), "ShapeScene.path_derivatives: size of dtheta");
  if (!dtheta.allFinite()) throw_invalid("ShapeScene.path_derivatives: dtheta is not finite");
  if (!(h > 0.0) || !std::isfinite(h)) throw_invalid("ShapeScene.path_derivatives: h must be positive and finite");
  if (!solved_) throw std::logic_error("ShapeScene.path_derivatives: solve the scene first");
  require_factorization("ShapeScene.path_derivatives");
  EquilibriumPath path;
  path.velocity = remembered_velocity(dtheta);
  StateCache& here = at_state();
  // the springs' targets move with theta; put them back however this ends
  struct Targets {
    GripCoupling& grips;
    const VecX& theta;
    ~Targets() { grips.set_theta(theta); }
  } targets{grips_, theta_};
  const VecX at = here.gradient.size() > 0 ? here.gradient : problem_->gradient(x_);
  for (int halving = 0; halving <= 10; ++halving, h *= 0.5) {
    // the gradient at a state with an inverted element is NaN, which is the admissibility test
    // (a non-finite force for any other reason is no probe either)
    grips_.set_theta(theta_ + h * dtheta);
    VecX second = problem_->gradient(x_ + h * path.velocity);
    if (!second.allFinite()) continue;
    grips_.set_theta(theta_ - h * dtheta);
    second += problem_->gradient(x_ - h * path.velocity);
    if (!second.allFinite()) continue;
    second -= 2.0 * at;
    // Phi = -dE/dx, so Phi'' = -(second) / h^2
    path.acceleration = solver_->solve_with_hessian(second * (-1.0 / (h * h))).col(0);
    return path;
  }
  throw std::runtime_error(
      "ShapeScene.path_derivatives: every step along dtheta inverts an element (or gives a non-finite force)");
}

MatX ShapeScene::finite_difference_sensitivity(double h) {
  if (!solved_) throw std::logic_error("ShapeScene.finite_difference_sensitivity: solve the scene first");
  if (!(h > 0.0)) throw_invalid("finite_difference_sensitivity: h must be positive");
  const VecX theta = theta_, x = x_;
  // every exit, normal or by exception, puts the scene and its solver back at (theta, x)
  const RestoreOnExit restore{*this, theta, x};
  return central_differences(theta, VecX::Constant(theta.size(), h), [&](const VecX& t) {
    return solve_perturbed(t, x, "finite_difference_sensitivity");
  });
}

SceneParameters ShapeScene::parameters() const {
  SceneParameters p;
  p.materials = materials_;
  p.grip_stiffness = grips_.stiffness();
  for (const Grip& g : grips_.grips()) p.grip_offsets.push_back(g.offset);
  return p;
}

std::vector<std::string> ShapeScene::parameter_names() const {
  std::vector<std::string> grip_names;
  for (const Grip& g : grips_.grips()) grip_names.push_back(g.name);
  return scene_parameter_names(grip_names, mesh_->region_names());
}

void ShapeScene::apply_parameters(const SceneParameters& p) {
  ++parameters_revision_;  // the force and dx/dtheta known at a state are not these parameters'
  materials_ = p.materials;
  grips_.set_stiffness(p.grip_stiffness);
  for (size_t e = 0; e < p.grip_offsets.size(); ++e) grips_.set_offset(static_cast<Index>(e), p.grip_offsets[e]);
  if (elastic_) elastic_->set_materials(materials_);
  if (gravity_energy_) gravity_energy_->set_densities(densities(materials_));
}

void ShapeScene::check_parameters(const SceneParameters& p, const char* who) const {
  p.validate();
  PLIANT_CHECK_SIZE(static_cast<Index>(p.grip_offsets.size()), static_cast<Index>(grips_.grips().size()),
                    std::string(who) + ": number of grip offsets (one per grip)");
  PLIANT_CHECK_SIZE(static_cast<Index>(p.materials.size()), mesh_->num_regions(),
                    std::string(who) + ": number of materials (one per region of the mesh)");
}

StaticsSummary ShapeScene::set_parameters(const SceneParameters& next) {
  check_parameters(next, "ShapeScene.set_parameters");
  if (!solved_) {
    apply_parameters(next);
    return solve_reference();
  }
  ensure_built();
  const SceneParameters before = parameters();
  // the first-order start x + H^-1 dF/dp dp, with the factorization held at the current state
  VecX predicted;
  if (solver_->has_exact_factorization() && grips_.theta() == theta_ && solver_->positions() == x_) {
    const VecX dp = next.to_vector() - before.to_vector();
    predicted = x_ + solver_->solve_with_hessian(parameter_force_jacobian() * dp).col(0);
  }
  apply_parameters(next);
  StaticsSummary s;
  if (predicted.size() > 0 && predicted.allFinite() && problem_->is_admissible(predicted, nullptr)) {
    grips_.set_theta(theta_);
    s = solver_->solve(as_positions(predicted));
    ++statics_solves_;
  }
  if (!s.converged() && s.status != StaticsStatus::INTERRUPTED) {
    solver_->set_positions(as_positions(x_));
    s = solver_->solve();
    ++statics_solves_;
  }
  if (s.converged()) {
    x_ = solver_->positions();
    remember_solver_gradient();
  } else {
    apply_parameters(before);
    restore_state(theta_, x_);
  }
  last_summary_ = s;
  return s;
}

MatX ShapeScene::parameter_force_jacobian() {
  if (!solved_) throw std::logic_error("ShapeScene.parameter_force_jacobian: solve the scene first");
  ensure_built();
  const Index n = x_.size();
  const Index regions = mesh_->num_regions();
  const Index k = 3 * regions;  // where K is
  MatX D(n, k + 1 + 3 * static_cast<Index>(grips_.grips().size()));
  MatX g_mu = MatX::Zero(n, regions), g_lambda = MatX::Zero(n, regions);
  elastic_->add_lame_gradients(x_, g_mu, g_lambda);
  for (Index r = 0; r < regions; ++r) {
    const Material& m = materials_[static_cast<size_t>(r)];
    // mu and lambda are both proportional to E
    const double E = m.youngs_modulus;
    D.col(3 * r) = -(m.mu() / E) * g_mu.col(r) - (m.lame_lambda() / E) * g_lambda.col(r);
    D.col(3 * r + 1) = -m.dmu_dnu() * g_mu.col(r) - m.dlambda_dnu() * g_lambda.col(r);
    D.col(3 * r + 2) = -gravity_energy_->density_gradient(r);
  }
  D.col(k) = grips_.force_stiffness_derivative(x_);
  D.rightCols(D.cols() - k - 1) = grips_.force_offset_jacobian();
  return D;
}

MatX ShapeScene::parameter_sensitivity() {
  if (!solved_) throw std::logic_error("ShapeScene.parameter_sensitivity: solve the scene first");
  ensure_built();
  require_factorization("ShapeScene.parameter_sensitivity");
  return solver_->solve_with_hessian(parameter_force_jacobian());
}

double ShapeScene::parameter_scale(Index k) const {
  const VecX p = parameters().to_vector();
  const Index regions = mesh_->num_regions();
  // per region E, nu, rho; then K; then the offsets
  if (k < 3 * regions) return k % 3 == 0 || (k % 3 == 2 && p[k] > 0.0) ? p[k] : 1.0;
  return k == 3 * regions ? p[k] : 1.0;
}

MatX ShapeScene::finite_difference_parameter_sensitivity(double h) {
  if (!solved_) throw std::logic_error("ShapeScene.finite_difference_parameter_sensitivity: solve the scene first");
  if (!(h > 0.0)) throw_invalid("finite_difference_parameter_sensitivity: h must be positive");
  ensure_built();
  const VecX theta = theta_, x = x_;
  const SceneParameters saved = parameters();
  // every exit puts the parameters back first, then the state (restore runs in reverse order)
  const RestoreOnExit restore{*this, theta, x};
  struct RestoreParameters {
    ShapeScene& scene;
    const SceneParameters& p;
    ~RestoreParameters() { scene.apply_parameters(p); }
  } restore_parameters{*this, saved};
  const VecX p0 = saved.to_vector();
  const Index num_grips = static_cast<Index>(saved.grip_offsets.size());
  VecX steps(p0.size());
  for (Index k = 0; k < p0.size(); ++k) steps[k] = h * parameter_scale(k);
  return central_differences(p0, steps, [&](const VecX& p) {
    apply_parameters(SceneParameters::from_vector(p, num_grips, mesh_->num_regions()));
    return solve_perturbed(theta, x, "finite_difference_parameter_sensitivity");
  });
}

VecX ShapeScene::solve_perturbed(const VecX& theta, const VecX& start, const char* who) {
  solver_->set_positions(as_positions(start));
  grips_.set_theta(theta);
  const StaticsSummary s = solver_->solve();
  ++statics_solves_;
  if (!s.converged()) throw std::runtime_error(std::string(who) + ": a perturbed statics solve failed: " + s.brief_report());
  return solver_->positions();
}

}  // namespace pliant
