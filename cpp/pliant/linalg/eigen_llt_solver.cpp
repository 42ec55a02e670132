#include "eigen_llt_solver.hpp"

#include <stdexcept>

namespace pliant {

void EigenLltSolver::analyze_pattern(const SparseMatrix& upper) {
  llt_.analyzePattern(upper);
  ok_ = false;
  cost_ = 0.0;
}

bool EigenLltSolver::factorize(const SparseMatrix& upper) {
  llt_.factorize(upper);
  ok_ = (llt_.info() == Eigen::Success);
  if (ok_ && cost_ == 0.0) {
    const auto& L = llt_.matrixL().nestedExpression();
    double flops = 0.0;
    for (Index j = 0; j < L.outerSize(); ++j) {
      const double c = L.outerIndexPtr()[j + 1] - L.outerIndexPtr()[j];
      flops += c * c;
    }
    if (L.nonZeros() > 0) cost_ = flops / (4.0 * static_cast<double>(L.nonZeros()));
  }
  return ok_;
}

MatX EigenLltSolver::solve(ConstRef<MatX> rhs) const {
  if (!ok_) throw std::logic_error("EigenLltSolver::solve without a successful factorization");
  return llt_.solve(MatX(rhs));
}

std::unique_ptr<LinearSolver> EigenLltSolver::twin(const SparseMatrix& upper) const {
  auto t = std::make_unique<EigenLltSolver>();
  t->analyze_pattern(upper);
  return t;
}

std::string EigenLltSolver::describe() const { return "Eigen SimplicialLLT (AMD ordering)"; }

}  // namespace pliant
