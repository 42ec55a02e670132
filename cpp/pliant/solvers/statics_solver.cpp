#include "statics_solver.hpp"

#include <algorithm>
#include <pliant/common/errors.hpp>
#include <pliant/common/timer.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace pliant {

const char* to_string(StaticsStatus s) {
  switch (s) {
    case StaticsStatus::CONVERGED: return "CONVERGED";
    case StaticsStatus::MAX_ITERATIONS: return "MAX_ITERATIONS";
    case StaticsStatus::STAGNATED: return "STAGNATED";
    case StaticsStatus::INTERRUPTED: return "INTERRUPTED";
    case StaticsStatus::LINE_SEARCH_FAILED: return "LINE_SEARCH_FAILED";
    case StaticsStatus::LINEAR_SOLVE_FAILED: return "LINEAR_SOLVE_FAILED";
    case StaticsStatus::INVALID_START: return "INVALID_START";
    case StaticsStatus::UNSTABLE: return "UNSTABLE";
  }
  return "UNKNOWN";
}

bool StaticsOptions::is_valid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why != nullptr) *why = m;
    return false;
  };
  if (!(relative_tolerance > 0.0) || !std::isfinite(relative_tolerance))
    return fail("relative_tolerance must be positive");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (max_line_search_steps < 1) return fail("max_line_search_steps must be >= 1");
  if (stagnation_window < 0) return fail("stagnation_window must be >= 0 (0 disables)");
  if (!(armijo > 0.0 && armijo < 0.5)) return fail("armijo must lie in (0, 0.5)");
  if (chord_steps < 0) return fail("chord_steps must be >= 0 (0 disables)");
  if (!(chord_contraction > 0.0 && chord_contraction < 1.0)) return fail("chord_contraction must lie in (0, 1)");
  if (krylov_iterations < 0) return fail("krylov_iterations must be >= 0 (0 disables)");
  if (!(krylov_min_cost >= 0.0) || std::isnan(krylov_min_cost))
    return fail("krylov_min_cost must be >= 0 (a cost in back-substitutions)");
  if (!(krylov_tolerance > 0.0 && krylov_tolerance < 1.0)) return fail("krylov_tolerance must lie in (0, 1)");
  if (prediction_order != 1 && prediction_order != 2) return fail("prediction_order must be 1 or 2");
  if (!(adopt_contraction >= 0.0 && adopt_contraction < 1.0))
    return fail("adopt_contraction must lie in [0, 1) (0 never adopts)");
  return true;
}

std::string StaticsSummary::brief_report() const {
  std::ostringstream s;
  s << to_string(status) << ": " << iterations << " Newton iterations, residual " << residual << " N (tol "
    << tolerance << " N), " << time_seconds * 1e3 << " ms";
  if (!message.empty()) s << "; " << message;
  return s.str();
}

StaticsSolver::StaticsSolver(std::shared_ptr<StaticsProblem> problem, const StaticsOptions& options)
    : problem_(std::move(problem)) {
  if (!problem_) throw_invalid("StaticsSolver: problem is null");
  set_options(options);
  x_ = flatten(problem_->mesh().rest_positions());
}

void StaticsSolver::set_options(const StaticsOptions& options) {
  std::string why;
  if (!options.is_valid(&why)) throw_invalid("StaticsOptions: ", why);
  if (!linear_ || linear_->name() != options.linear_solver) {
    linear_ = make_linear_solver(options.linear_solver);
    forget_kept();
    analyzed_version_ = -1;
    factor_current_ = adoptable_ = false;
    chord_basis_ = false;
  }
  if (!options.keep_factorization) forget_kept();
  options_ = options;
}

void StaticsSolver::set_positions(ConstRef<MatX3> positions) {
  PLIANT_CHECK_SIZE(positions.rows(), problem_->mesh().num_nodes(), "StaticsSolver.set_positions: rows");
  VecX x = flatten(positions);
  std::string why;
  if (!problem_->is_admissible(x, &why)) throw_invalid("StaticsSolver.set_positions: ", why);
  x_ = x;
  moved();
}

void StaticsSolver::moved() {
  factor_current_ = false;
  adoptable_ = false;
  last_gradient_.resize(0);
  auto holds_x = [&](const Kept& k) {
    return k.valid && k.revision == problem_->hessian_revision() && k.x == x_;
  };
  if (!holds_x(kept_)) {
    if (!holds_x(spare_kept_)) return;
    std::swap(linear_, spare_);
    std::swap(kept_, spare_kept_);
  }
  factor_current_ = factor_exact_ = true;
  adopted_ = kept_.adopted;
  factor_revision_ = chord_revision_ = kept_.revision;
  chord_basis_ = true;
}

void StaticsSolver::forget_kept() {
  kept_ = spare_kept_ = Kept{};
  spare_.reset();
}

void StaticsSolver::keep_factorization() {
  if (!options_.keep_factorization) return;
  kept_.valid = true;
  kept_.adopted = adopted_;
  kept_.x = x_;
  kept_.revision = factor_revision_;
}

void StaticsSolver::set_fixed_nodes(ConstRef<VecXi> nodes, ConstRef<MatX3> positions) {
  last_gradient_.resize(0);  // its fixed rows are zero
  const Index n = problem_->mesh().num_nodes();
  PLIANT_CHECK_SIZE(positions.rows(), nodes.size(), "StaticsSolver.set_fixed_nodes: rows of positions");
  for (Index k = 0; k < nodes.size(); ++k) {
    if (nodes[k] < 0 || nodes[k] >= n)
      throw_out_of_range("StaticsSolver.set_fixed_nodes: node ", nodes[k], " outside [0, ", n, ")");
    if (!positions.row(k).allFinite())
      throw_invalid("StaticsSolver.set_fixed_nodes: position of node ", nodes[k], " is not finite");
  }
  fixed_nodes_ = nodes;
  fixed_positions_ = positions;
  dof_fixed_.assign(static_cast<size_t>(3 * n), 0);
  for (Index k = 0; k < nodes.size(); ++k)
    for (int c = 0; c < 3; ++c) dof_fixed_[static_cast<size_t>(3 * nodes[k] + c)] = 1;
  fixed_version_ = -1;
  factor_current_ = adoptable_ = false;
  chord_basis_ = false;  // the fixed rows of the held matrix changed
  forget_kept();
}

void StaticsSolver::clear_fixed_nodes() { set_fixed_nodes(VecXi(0), MatX3(0, 3)); }

void StaticsSolver::ensure_pattern() {
  BlockAssembler& H = problem_->assembler();
  if (analyzed_version_ != problem_->pattern_version()) {
    linear_->analyze_pattern(H.matrix());
    analyzed_version_ = problem_->pattern_version();
    factor_current_ = false;
    chord_basis_ = false;
    forget_kept();
    fixed_version_ = -1;
    diag_idx_.clear();
    for (int c = 0; c < H.matrix().cols(); ++c) diag_idx_.push_back(H.value_index(c, c));
  }
  if (fixed_version_ != analyzed_version_) {
    // entries to overwrite so fixed DOFs become identity rows and columns
    fixed_offdiag_idx_.clear();
    fixed_diag_idx_.clear();
    if (!dof_fixed_.empty()) {
      const SparseMatrix& A = H.matrix();
      for (int c = 0; c < A.cols(); ++c)
        for (int p = A.outerIndexPtr()[c]; p < A.outerIndexPtr()[c + 1]; ++p) {
          const int r = A.innerIndexPtr()[p];
          if (!dof_fixed_[static_cast<size_t>(r)] && !dof_fixed_[static_cast<size_t>(c)]) continue;
          (r == c ? fixed_diag_idx_ : fixed_offdiag_idx_).push_back(p);
        }
    }
    fixed_version_ = analyzed_version_;
  }
}

void StaticsSolver::apply_fixed(VecX& g) const {
  for (Index k = 0; k < fixed_nodes_.size(); ++k) g.segment<3>(3 * fixed_nodes_[k]).setZero();
}

void StaticsSolver::apply_fixed_to_matrix() {
  double* v = problem_->assembler().matrix().valuePtr();
  for (int p : fixed_offdiag_idx_) v[p] = 0.0;
  for (int p : fixed_diag_idx_) v[p] = 1.0;
}

double StaticsSolver::max_nodal_force(const VecX& g) const {
  double r = 0.0;
  for (Index i = 0; i < g.size() / 3; ++i) r = std::max(r, g.segment<3>(3 * i).norm());
  return r;
}

bool StaticsSolver::factorize_assembled() {
  if (kept_.valid) {  // into the other factor, over the older kept one if any
    if (!spare_) spare_ = linear_->twin(problem_->assembler().matrix());
    std::swap(linear_, spare_);
    std::swap(kept_, spare_kept_);
  }
  kept_.valid = false;
  adopted_ = adoptable_ = false;
  ++total_factorizations_;
  return linear_->factorize(problem_->assembler().matrix());
}

bool StaticsSolver::factorize_current(const VecX& x, bool project, StaticsSummary& s, bool* exact) {
  auto assemble = [&](bool proj) {
    ScopedTimer t(s.assembly_seconds);
    problem_->assemble_hessian(x, proj);
    apply_fixed_to_matrix();
  };
  auto factor = [&]() {
    ScopedTimer t(s.factorization_seconds);
    ++s.factorizations;
    return factorize_assembled();
  };
  *exact = !project;
  chord_basis_ = false;
  assemble(project);
  if (factor()) {
    chord_basis_ = *exact;
    chord_revision_ = problem_->hessian_revision();
    return true;
  }
  if (!project && options_.projection == PsdProjection::AUTO) {
    s.used_projection = true;
    *exact = false;
    assemble(true);
    if (factor()) return true;
  }
  // still singular (e.g. a free rigid motion): regularise the diagonal, growing the shift
  *exact = false;
  double* v = problem_->assembler().matrix().valuePtr();
  double scale = 0.0;
  for (int p : diag_idx_) scale = std::max(scale, std::abs(v[p]));
  if (!(scale > 0.0)) scale = 1.0;
  double shift = 1e-10 * scale, applied = 0.0;
  for (int attempt = 0; attempt < 8; ++attempt, shift *= 100.0) {
    for (int p : diag_idx_) v[p] += shift - applied;
    applied = shift;
    if (factor()) return true;
  }
  return false;
}

StaticsSummary StaticsSolver::solve(ConstRef<MatX3> start) {
  PLIANT_CHECK_SIZE(start.rows(), problem_->mesh().num_nodes(), "StaticsSolver.solve: rows of start");
  // a rejected start loses nothing: the positions, and the factorization as current as it was
  // there (kept or not), which solve() refuses it before touching
  ensure_pattern();  // (a new pattern drops the factorization whatever the start)
  const VecX keep = x_;
  const bool current = factor_current_, adoptable = adoptable_;
  VecX gradient = last_gradient_;
  x_ = flatten(start);
  moved();
  StaticsSummary s = solve();
  if (s.status == StaticsStatus::INVALID_START) {
    x_ = keep;
    moved();
    factor_current_ = factor_current_ || current;
    adoptable_ = adoptable;
    last_gradient_ = std::move(gradient);
  }
  return s;
}

namespace {

// A final chord step is taken when f^2 / f' is within this fraction of the tolerance: with a
// Lipschitz Hessian the step with the iterate before's factorization leaves about 2 f^2 / f',
// twice what Newton's contraction alone suggests. Where it does not converge after all (the first
// Newton steps far from the solution are not yet quadratic), Newton factorizes one step later: one
// back-substitution and one force evaluation lost, no factorization.
constexpr double kFinalChordMargin = 0.5;

// In Newton's final phase (the residual already 1000x below where it started; before that it
// may wander while the energy drops), the best residual of the last `window` iterates is no
// better than half the best before them.
bool stagnated(const std::vector<double>& history, int window) {
  const auto n = static_cast<int>(history.size());
  if (window <= 0 || n <= window) return false;
  const double before = *std::min_element(history.begin(), history.end() - window);
  const double recent = *std::min_element(history.end() - window, history.end());
  return before <= 1e-3 * history.front() && recent > 0.5 * before;
}

}  // namespace

StaticsSummary StaticsSolver::solve() {
  Timer total;
  StaticsSummary s;
  ensure_pattern();
  // the held factorization is still the Hessian at x_ unless something changed it
  const bool reuse = options_.reuse_factorization && factor_current_ &&
                     factor_revision_ == problem_->hessian_revision();
  factor_current_ = false;
  adoptable_ = false;
  s.tolerance = options_.relative_tolerance * problem_->reference_force();
  // no factorization at the start, but one of the exact Hessian at an earlier state: preconditioned
  // steps, else chord steps
  const bool basis = !reuse && chord_basis_ && chord_revision_ == problem_->hessian_revision() &&
                     analyzed_version_ == problem_->pattern_version();
  bool krylov = basis && options_.krylov_iterations > 0 &&
                linear_->factorization_cost() >= options_.krylov_min_cost;
  bool chord = basis && !krylov && options_.chord_steps > 0;
  // the last step was a full Newton step with the exact Hessian (a basis for a final chord step),
  // or was that final chord step
  bool newton_full = false, final_chord = false;
  bool factored_here = false;  // the factorization in use was made by this solve (at factored_x_)

  VecX x = x_;
  for (Index k = 0; k < fixed_nodes_.size(); ++k) x.segment<3>(3 * fixed_nodes_[k]) = fixed_positions_.row(k).transpose();
  std::string why;
  if (!problem_->is_admissible(x, &why)) {
    s.status = StaticsStatus::INVALID_START;
    s.message = "start state is not admissible: " + why;
    s.time_seconds = total.seconds();
    return s;
  }

  double E;
  VecX g;
  {
    ScopedTimer t(s.assembly_seconds);
    E = problem_->value(x);
    g = problem_->gradient(x);
  }
  apply_fixed(g);
  s.status = StaticsStatus::MAX_ITERATIONS;
  for (int it = 0;; ++it) {
    s.residual = max_nodal_force(g);
    s.residual_history.push_back(s.residual);

    // a chord step while the last one cut the force well enough, else Newton from here on
    if (chord && (it >= options_.chord_steps ||
                  (it > 0 && s.residual > options_.chord_contraction * s.residual_history[static_cast<size_t>(it - 1)])))
      chord = false;
    const bool chord_step = chord && s.residual > s.tolerance;
    const bool krylov_step = krylov && s.residual > s.tolerance;
    // Newton's last step with the factorization of the iterate before (StaticsOptions::
    // final_chord_step): after a full Newton step that cut the force from f' to f, a step with
    // that Hessian cuts it about as much again, to ~f^2 / f'
    const bool final_chord_step =
        options_.final_chord_step && newton_full && s.residual > s.tolerance && it < options_.max_iterations &&
        s.residual * s.residual <= kFinalChordMargin * s.tolerance * s.residual_history[static_cast<size_t>(it - 1)];
    const bool borrowed = chord || krylov || final_chord;  // the held factorization is not x's
    // converged (after a step, or at a start away from the held factorization), with the
    // factorization at the solution left to whoever needs it
    const bool deferred = defer_final_ && !(it == 0 && reuse) && s.residual <= s.tolerance;
    if (chord_step || krylov_step || final_chord_step) {
      factor_exact_ = false;  // what is held is not the Hessian at x
    } else if (!(it == 0 && reuse) && !(borrowed && s.residual <= s.tolerance) && !deferred) {
      bool exact = false;
      const bool project = options_.projection == PsdProjection::ALWAYS;
      if (!factorize_current(x, project, s, &exact)) {
        s.status = StaticsStatus::LINEAR_SOLVE_FAILED;
        s.message = "the Hessian is not positive definite even regularised (is the object held?)";
        break;
      }
      factored_x_ = x;
      factored_here = true;
      factor_exact_ = exact;
      factor_revision_ = problem_->hessian_revision();
      final_chord = false;
    }
    factor_current_ = !(chord || krylov || final_chord || final_chord_step) && !deferred;
    if (s.residual <= s.tolerance) {
      s.status = StaticsStatus::CONVERGED;
      if (deferred) {  // what is held is an earlier iterate's: factorize_exact_hessian() makes it
        // or adopt_factorization() takes it, if the last step was made with it and it is exact
        adoptable_ = factored_here && (newton_full || final_chord);
        factor_exact_ = false;
        break;
      }
      // converged by chord or preconditioned steps: the held factorization is from elsewhere; or
      // at the start, with an adopted one nobody accepts now: the exact one decides stability
      if (borrowed || (adopted_ && !accept_adopted_)) factor_exact_ = false;
      if (!factor_exact_) {
        // balanced forces, but is it a minimum? Only if the exact Hessian is positive definite
        ScopedTimer t(s.factorization_seconds);
        problem_->assemble_hessian(x, false);
        apply_fixed_to_matrix();
        ++s.factorizations;
        factor_exact_ = factorize_assembled();
        factor_current_ = factor_exact_;
        factor_revision_ = problem_->hessian_revision();
        chord_basis_ = factor_exact_;
        chord_revision_ = factor_revision_;
        if (!factor_exact_) {
          s.status = StaticsStatus::UNSTABLE;
          s.message = "the forces balance, but the exact Hessian is not positive definite there: an unstable equilibrium";
        }
      }
      break;
    }
    if (interrupt_ && interrupt_()) {  // after the convergence test: a solved state is never lost
      s.status = StaticsStatus::INTERRUPTED;
      s.message = "interrupted";
      break;
    }
    if (it >= options_.max_iterations) {
      s.message = "no convergence within max_iterations";
      break;
    }
    if (stagnated(s.residual_history, options_.stagnation_window)) {
      s.status = StaticsStatus::STAGNATED;
      s.message = "the residual stopped decreasing (the best of the last " +
                  std::to_string(options_.stagnation_window) + " iterations did not halve it)";
      break;
    }
    VecX d;
    if (krylov_step) {
      if (!preconditioned_newton_step(x, g, d, s)) {  // Newton from this iterate on
        krylov = false;
        s.residual_history.pop_back();
        --it;
        continue;
      }
    } else {
      ScopedTimer t(s.linear_solve_seconds);
      d = -linear_->solve(g).col(0);
    }
    apply_fixed(d);
    const double slope = g.dot(d);
    // backtracking: the energy is +inf at inverted states, so those steps are rejected here
    ScopedTimer t(s.line_search_seconds);
    double alpha = 1.0;
    bool accepted = false;
    VecX xt, gt;
    double Et = 0.0;
    for (int ls = 0; ls < options_.max_line_search_steps; ++ls, alpha *= 0.5) {
      xt = x + alpha * d;
      Et = problem_->value(xt);
      if (!std::isfinite(Et)) continue;
      if (Et <= E + options_.armijo * alpha * slope) {
        accepted = true;
      } else if (Et - E <= 1e-12 * std::max(std::abs(E), std::abs(Et))) {
        // energy differences lost in round-off near the solution: accept if the force drops
        gt = problem_->gradient(xt);
        apply_fixed(gt);
        accepted = max_nodal_force(gt) < s.residual;
        if (!accepted) continue;
      }
      if (accepted) break;
    }
    if (!accepted && (chord_step || krylov_step || final_chord_step)) {
      // the earlier Hessian misleads here: Newton from this iterate
      chord = krylov = newton_full = false;
      s.residual_history.pop_back();
      --it;
      continue;
    }
    if (!accepted) {
      s.status = StaticsStatus::LINE_SEARCH_FAILED;
      s.message = "no admissible step decreased the energy";
      break;
    }
    if (chord_step) {
      ++s.chord_steps;
      if (alpha < 1.0) chord = false;  // a cut step: the earlier Hessian no longer models it well
    }
    if (krylov_step) ++s.krylov_steps;
    if (final_chord_step) ++s.chord_steps;
    final_chord = final_chord_step;
    newton_full = !chord_step && !krylov_step && !final_chord_step && factor_exact_ && alpha == 1.0;
    x = xt;
    E = Et;
    g = problem_->gradient(x);
    apply_fixed(g);
    ++s.iterations;
    factor_current_ = false;
    if (!g.allFinite()) {  // cannot happen at an admissible state; guard the never-NaN promise
      s.status = StaticsStatus::LINE_SEARCH_FAILED;
      s.message = "non-finite force at an accepted state";
      break;
    }
  }
  x_ = x;
  last_gradient_ = std::move(g);  // at x: every exit from the loop has it so
  if (s.converged() && factor_current_ && factor_exact_) keep_factorization();
  s.energy = E;
  s.time_seconds = total.seconds();
  return s;
}

bool StaticsSolver::preconditioned_newton_step(const VecX& x, const VecX& g, VecX& d, StaticsSummary& s) {
  {
    ScopedTimer t(s.assembly_seconds);
    problem_->assemble_hessian(x, false);
    apply_fixed_to_matrix();
  }
  ScopedTimer t(s.linear_solve_seconds);
  const auto H = problem_->assembler().matrix().selfadjointView<Eigen::Upper>();
  // the Newton direction to krylov_tolerance of |g|, and no further than a tenth of the force
  // tolerance: beyond that the outer iteration's own error dominates
  const double stop = std::max(options_.krylov_tolerance * g.norm(), 0.1 * s.tolerance);
  const int limit = options_.krylov_iterations;
  d = VecX::Zero(g.size());
  VecX r = -g;
  VecX z = linear_->solve(r).col(0);
  VecX p = z, q(g.size());
  double rz = r.dot(z);
  for (int i = 0; i < limit; ++i) {
    ++s.krylov_iterations;
    q.noalias() = H * p;
    const double curvature = p.dot(q);
    if (!(curvature > 0.0)) return false;  // H(x) is not positive definite along p
    const double a = rz / curvature;
    d.noalias() += a * p;
    r.noalias() -= a * q;
    if (r.norm() <= stop) return d.allFinite();
    z = linear_->solve(r).col(0);
    const double rz_next = r.dot(z);
    p = z + (rz_next / rz) * p;
    rz = rz_next;
  }
  return false;
}

bool StaticsSolver::has_exact_factorization() const {
  // also stale when a term's Hessian-affecting parameters or the pattern changed since
  return factor_exact_ && factor_current_ && (!adopted_ || accept_adopted_) &&
         factor_revision_ == problem_->hessian_revision() && analyzed_version_ == problem_->pattern_version();
}

bool StaticsSolver::adopt_factorization() {
  adoption_contraction_ = std::numeric_limits<double>::quiet_NaN();
  if (!adoptable_ || factor_current_ || options_.adopt_contraction <= 0.0 ||
      factor_revision_ != problem_->hessian_revision() || analyzed_version_ != problem_->pattern_version() ||
      last_gradient_.size() != x_.size())
    return false;
  adoptable_ = false;
  // the simplified-Newton correction at x with the held factorization, against the step that
  // reached x from where it was made: their ratio is the contraction (Deuflhard's Theta)
  VecX correction = linear_->solve(last_gradient_).col(0);
  apply_fixed(correction);
  const double step = (x_ - factored_x_).norm();
  adoption_contraction_ = step > 0.0 ? correction.norm() / step : std::numeric_limits<double>::infinity();
  if (!(adoption_contraction_ <= options_.adopt_contraction)) return false;
  factor_current_ = factor_exact_ = adopted_ = true;
  chord_basis_ = true;
  chord_revision_ = factor_revision_;
  keep_factorization();
  return true;
}

bool StaticsSolver::factorize_exact_hessian() {
  if (has_exact_factorization()) return true;
  ensure_pattern();
  problem_->assemble_hessian(x_, false);
  apply_fixed_to_matrix();
  factor_current_ = factorize_assembled();
  factor_exact_ = factor_current_;
  factor_revision_ = problem_->hessian_revision();
  chord_basis_ = factor_current_;
  chord_revision_ = factor_revision_;
  if (factor_current_) keep_factorization();
  return factor_current_;
}

MatX StaticsSolver::solve_with_hessian(ConstRef<MatX> rhs) const {
  PLIANT_CHECK_SIZE(rhs.rows(), problem_->num_dofs(), "StaticsSolver.solve_with_hessian: rows of rhs");
  if (!factor_current_ || factor_revision_ != problem_->hessian_revision() ||
      analyzed_version_ != problem_->pattern_version())
    throw std::logic_error("StaticsSolver.solve_with_hessian: no valid factorization at the current positions");
  MatX b = rhs;
  for (Index k = 0; k < fixed_nodes_.size(); ++k) b.middleRows<3>(3 * fixed_nodes_[k]).setZero();
  MatX y = linear_->solve(b);
  for (Index k = 0; k < fixed_nodes_.size(); ++k) y.middleRows<3>(3 * fixed_nodes_[k]).setZero();
  return y;
}

}  // namespace pliant
