#include "linear_solver.hpp"

#include <pliant/common/config.hpp>
#include <pliant/common/errors.hpp>
#include <pliant/linalg/eigen_llt_solver.hpp>
#if PLIANT_WITH_CHOLMOD
#include <pliant/linalg/cholmod_solver.hpp>
#endif

namespace pliant {

std::unique_ptr<LinearSolver> make_linear_solver(const std::string& name) {
  if (name == "eigen") return std::make_unique<EigenLltSolver>();
#if PLIANT_WITH_CHOLMOD
  if (name == "cholmod") return std::make_unique<CholmodSolver>(CholmodSolver::Mode::AUTO);
  if (name == "cholmod_supernodal") return std::make_unique<CholmodSolver>(CholmodSolver::Mode::SUPERNODAL);
  if (name == "cholmod_simplicial") return std::make_unique<CholmodSolver>(CholmodSolver::Mode::SIMPLICIAL);
#endif
  std::string names;
  for (const auto& n : available_linear_solvers()) names += (names.empty() ? "" : ", ") + n;
  throw_invalid("unknown linear solver '", name, "' (available in this build: ", names, ")");
}

std::vector<std::string> available_linear_solvers() {
#if PLIANT_WITH_CHOLMOD
  return {"cholmod", "cholmod_supernodal", "cholmod_simplicial", "eigen"};
#else
  return {"eigen"};
#endif
}

std::string default_linear_solver() { return PLIANT_WITH_CHOLMOD ? "cholmod" : "eigen"; }

}  // namespace pliant
