#pragma once
#include <pliant/linalg/linear_solver.hpp>

#include <cholmod.h>

namespace pliant {

/// RAII owner of a cholmod_common and one factor. CHOLMOD's supernodal module is GPL-licensed.
class CholmodSolver final : public LinearSolver {
 public:
  enum class Mode { AUTO, SUPERNODAL, SIMPLICIAL };
  explicit CholmodSolver(Mode mode = Mode::AUTO);
  ~CholmodSolver() override;
  CholmodSolver(const CholmodSolver&) = delete;
  CholmodSolver& operator=(const CholmodSolver&) = delete;

  std::string name() const override;
  void analyze_pattern(const SparseMatrix& upper) override;
  bool factorize(const SparseMatrix& upper) override;
  MatX solve(ConstRef<MatX> rhs) const override;
  bool has_factorization() const override { return ok_; }
  std::string describe() const override;
  /// CHOLMOD's flop count of the analysis over 4 nnz(L).
  double factorization_cost() const override;
  /// A copy of the analysed factor (cholmod_copy_factor): the same ordering and supernodes.
  std::unique_ptr<LinearSolver> twin(const SparseMatrix& upper) const override;
  /// BLAS threads the numeric factorization runs on: one, PLIANT_BLAS_THREADS=N for N, or with
  /// PLIANT_BLAS_THREADS=auto every core for factorizations of at least kParallelBlasFlops.
  int blas_threads() const { return blas_threads_; }
  /// Flops of the factorization (CHOLMOD's analysis) from which "auto" runs BLAS on every core:
  /// on an idle machine 2 threads cut a 93k-tet factorization (17.5 Gflop) by a quarter but
  /// slowed an 11k-tet one (0.26 Gflop) by a sixth.
  static constexpr double kParallelBlasFlops = 1e10;

 private:
  cholmod_sparse view(const SparseMatrix& upper) const;
  Mode mode_;
  mutable cholmod_common common_;
  cholmod_factor* factor_ = nullptr;
  bool ok_ = false;
  int blas_threads_ = 1;
};

}  // namespace pliant
