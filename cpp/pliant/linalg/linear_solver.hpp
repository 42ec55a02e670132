#pragma once
/// @file
/// Sparse symmetric positive-definite solvers behind one interface, created by name, with the
/// symbolic analysis, the numeric factorization and the solves as separate calls so one
/// factorization serves Newton and the sensitivity solves on the same matrix.

#include <pliant/common/types.hpp>

#include <memory>
#include <string>
#include <vector>

namespace pliant {

/// Solver for A x = b with A symmetric positive definite, given by its upper triangle.
class LinearSolver {
 public:
  virtual ~LinearSolver() = default;
  /// Name as accepted by make_linear_solver.
  virtual std::string name() const = 0;
  /// Symbolic analysis (fill-reducing ordering); once per sparsity pattern.
  virtual void analyze_pattern(const SparseMatrix& upper) = 0;
  /// Numeric factorization; false when A is not positive definite (a status, not an error).
  /// @pre analyze_pattern was called on a matrix with the same pattern.
  virtual bool factorize(const SparseMatrix& upper) = 0;
  /// Solve with the last successful factorization. @param[in] rhs n x k. @pre factorize() returned true.
  virtual MatX solve(ConstRef<MatX> rhs) const = 0;
  /// Whether a successful factorization is held.
  virtual bool has_factorization() const = 0;
  /// What one numeric factorization costs in solves with one right-hand side: its flops over a
  /// solve's 4 nnz(L), from the analysis (CHOLMOD) or the first factorization (Eigen); 0 while
  /// not known. It grows with the mesh (16 on the default bar of 1458 tets, 52 at 11664, 193
  /// at 93312): what decides whether iterative steps preconditioned with an earlier
  /// factorization pay (StaticsOptions::krylov_min_cost).
  virtual double factorization_cost() const = 0;
  /// Short description of the factorization (method, fill-in), for reports.
  virtual std::string describe() const = 0;
  /// A second solver of the same kind, with this one's analysis of the pattern of `upper`, so
  /// that two factorizations of one pattern can be held at once (see StaticsOptions::
  /// keep_factorization). It may also hold a copy of this one's factorization; its factorize()
  /// gives the same factor for the same matrix. @pre analyze_pattern(upper) was called here.
  virtual std::unique_ptr<LinearSolver> twin(const SparseMatrix& upper) const = 0;
};

/// Create a solver by name: "cholmod" (CHOLMOD, supernodal or simplicial as CHOLMOD judges
/// best), "cholmod_supernodal", "cholmod_simplicial", or "eigen" (Eigen's SimplicialLLT, the
/// fallback without CHOLMOD). @throws std::invalid_argument for an unknown or unavailable name.
std::unique_ptr<LinearSolver> make_linear_solver(const std::string& name);

/// The names make_linear_solver accepts in this build.
std::vector<std::string> available_linear_solvers();

/// The default solver name of this build ("cholmod" when compiled with it, else "eigen").
std::string default_linear_solver();

}  // namespace pliant
