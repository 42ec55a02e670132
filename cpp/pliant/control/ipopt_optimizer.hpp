#pragma once
/// @file
/// Ipopt over the joint angles: joint limits as hard bounds, sphere-pair distances as hard
/// inequality constraints d_p(theta) >= 0, the remaining objective terms as the cost.

#include <pliant/control/optimizer.hpp>

namespace pliant {

/// Minimise with Ipopt (limited-memory Hessian). Barrier terms of the objective are not part of
/// the cost: JointLimitBarrier becomes the variable bounds and CollisionBarrier's collision model
/// the constraints. Statics failures are reported to Ipopt as evaluation errors (it then shortens
/// its step). Always returns a configuration within the limits.
OptimizationResult minimize_with_ipopt(ReducedProblem& problem, ConstRef<VecX> theta_start, const OptimizerOptions& options);

}  // namespace pliant
