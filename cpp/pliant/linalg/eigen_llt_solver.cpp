#include "eigen_llt_solver.hpp"

#include <stdexcept>

namespace pliant {

void EigenLltSolver::analyze_pattern(const SparseMatrix& upper) {
  llt_.analyzePattern(upper);
  ok_ = false;
}

bool EigenLltSolver::factorize(const SparseMatrix& upper) {
  llt_.factorize(upper);
  ok_ = (llt_.info() == Eigen::Success);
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
