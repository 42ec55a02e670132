#pragma once
#include <pliant/linalg/linear_solver.hpp>

#include <Eigen/SparseCholesky>

namespace pliant {

/// Eigen's SimplicialLLT with AMD ordering: the solver that needs no GPL code.
class EigenLltSolver final : public LinearSolver {
 public:
  std::string name() const override { return "eigen"; }
  void analyze_pattern(const SparseMatrix& upper) override;
  bool factorize(const SparseMatrix& upper) override;
  MatX solve(ConstRef<MatX> rhs) const override;
  bool has_factorization() const override { return ok_; }
  std::string describe() const override;
  /// From the factor's column counts c_j: sum c_j^2 flops over 4 nnz(L).
  double factorization_cost() const override { return cost_; }
  /// A new solver that analyses `upper` (AMD is deterministic: the same ordering).
  std::unique_ptr<LinearSolver> twin(const SparseMatrix& upper) const override;

 private:
  Eigen::SimplicialLLT<SparseMatrix, Eigen::Upper> llt_;
  bool ok_ = false;
  double cost_ = 0.0;  // of this pattern, known after its first factorization
};

}  // namespace pliant
