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

 private:
  cholmod_sparse view(const SparseMatrix& upper) const;
  Mode mode_;
  mutable cholmod_common common_;
  cholmod_factor* factor_ = nullptr;
  bool ok_ = false;
};

}  // namespace pliant
