#pragma once
/// @file
/// The interface every energy term of the statics problem implements.

#include <pliant/common/types.hpp>
#include <pliant/linalg/block_assembler.hpp>

#include <cstdint>
#include <string>

namespace pliant {

/// A term E(x) of the total energy, x the flat 3n vector of node positions (m), E in joules.
///
/// Terms declare their Hessian blocks once (declare_pattern), are bound to the frozen pattern
/// once (bind), then add their values into it at every Newton iteration (add_hessian).
class Energy {
 public:
  virtual ~Energy() = default;
  /// Short name for reports.
  virtual std::string name() const = 0;
  /// E(x); +infinity where the term is not defined (e.g. an inverted element).
  virtual double value(const VecX& x) const = 0;
  /// g += dE/dx; g all NaN where the term is undefined at x (an inverted element).
  virtual void add_gradient(const VecX& x, VecX& g) const = 0;
  /// H += d2E/dx2 (upper triangle), each element block projected to PSD when project_psd.
  virtual void add_hessian(const VecX& x, BlockAssembler& H, bool project_psd) const = 0;
  /// Declare the blocks add_hessian may touch.
  virtual void declare_pattern(BlockAssembler& H) const = 0;
  /// Cache slots into the frozen pattern of H. Called after H.finalize().
  virtual void bind(const BlockAssembler& H) = 0;
  /// Counter that changes whenever a parameter change alters the Hessian (e.g. a stiffness);
  /// moving targets does not. Lets the solver reuse a factorization across solves.
  virtual std::uint64_t hessian_revision() const { return 0; }
  /// Whether x is admissible for this term; when not, *why names the reason (element index).
  virtual bool is_admissible(const VecX& x, std::string* why) const {
    (void)x;
    (void)why;
    return true;
  }
};

}  // namespace pliant
