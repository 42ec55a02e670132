#include "common.hpp"

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/fem/material.hpp>
#include <pliant/linalg/serial_openmp.hpp>
#include <pliant/solvers/statics_solver.hpp>

#include <nanobind/stl/optional.h>

#include <optional>
#include <sstream>

namespace pliant::bindings {
namespace {

VecX flat_positions(ConstRef<MatX3> positions, Index num_nodes, const char* what) {
  PLIANT_CHECK_SIZE(positions.rows(), num_nodes, what);
  return flatten(positions);
}

MatX3 to_positions(const VecX& x) { return as_positions(x); }

// Full symmetric matrix from the stored upper triangle, for Python users and tests.
SparseMatrix full_symmetric(const SparseMatrix& upper) {
  SparseMatrix lower = upper.transpose();
  SparseMatrix full = upper + lower;
  full.diagonal() = upper.diagonal();
  return full;
}

// Hessian of one term alone on its own pattern (tests and tutorials; the solver never uses this).
SparseMatrix energy_hessian(Energy& e, ConstRef<MatX3> positions, bool project_psd) {
  const Index n = positions.rows();
  BlockAssembler H(n);
  e.declare_pattern(H);
  H.finalize();
  e.bind(H);
  H.set_zero();
  e.add_hessian(flatten(positions), H, project_psd);
  return full_symmetric(H.matrix());
}

}  // namespace

void bind_fem(nb::module_& m) {
  nb::class_<Material>(m, "Material",
                       "Compressible neo-Hookean material (SI units). Defaults: a soft foam,\n"
                       "E = 50 kPa, nu = 0.3, rho = 40 kg/m^3.")
      .def(
          "__init__",
          [](Material* self, double E, double nu, double rho) {
            new (self) Material{E, nu, rho};
            self->validate();
          },
          "youngs_modulus"_a = 50e3, "poisson_ratio"_a = 0.3, "density"_a = 40.0)
      .def_rw("youngs_modulus", &Material::youngs_modulus, "E (Pa)")
      .def_rw("poisson_ratio", &Material::poisson_ratio, "nu")
      .def_rw("density", &Material::density, "rho (kg/m^3)")
      .def_prop_ro("mu", &Material::mu, "Shear modulus mu = E / (2 (1 + nu)) (Pa).")
      .def_prop_ro("lame_lambda", &Material::lame_lambda, "Lame lambda = E nu / ((1 + nu)(1 - 2 nu)) (Pa).")
      .def("validate", &Material::validate)
      .def("__repr__", [](const Material& mat) {
        std::ostringstream s;
        s << "Material(youngs_modulus=" << mat.youngs_modulus << ", poisson_ratio=" << mat.poisson_ratio
          << ", density=" << mat.density << ")";
        return s.str();
      });

  nb::class_<Energy>(m, "Energy",
                     "An energy term E(x) of the statics problem; x as (n, 3) node positions (m).")
      .def_prop_ro("name", &Energy::name)
      .def(
          "value", [](const Energy& e, ConstRef<MatX3> x) { return e.value(flatten(x)); }, "positions"_a,
          "E(x) in joules; inf where undefined (an inverted element).")
      .def(
          "gradient",
          [](const Energy& e, ConstRef<MatX3> x) {
            VecX g = VecX::Zero(3 * x.rows());
            e.add_gradient(flatten(x), g);
            return to_positions(g);
          },
          "positions"_a, "dE/dx as (n, 3), newtons (the negative of the nodal forces).")
      .def("hessian", &energy_hessian, "positions"_a, "project_psd"_a = false,
           "d2E/dx2 as a symmetric scipy.sparse matrix (3n x 3n, N/m); DOF 3i + c is node i, axis c.")
      .def(
          "is_admissible",
          [](const Energy& e, ConstRef<MatX3> x) {
            std::string why;
            const bool ok = e.is_admissible(flatten(x), &why);
            return std::make_pair(ok, why);
          },
          "positions"_a, "(ok, reason): whether the term is defined at x, and why not.");

  nb::class_<NeoHookeanEnergy, Energy>(m, "NeoHookeanEnergy",
                                       "Elastic energy sum_e V_e Psi(F_e) of a TetMesh, compressible neo-Hookean.")
      .def("__init__",
           [](NeoHookeanEnergy* self, std::shared_ptr<TetMesh> mesh, const Material& material) {
             new (self) NeoHookeanEnergy(std::move(mesh), material);
           },
           "mesh"_a, "material"_a)
      .def("__init__",
           [](NeoHookeanEnergy* self, std::shared_ptr<TetMesh> mesh, const std::vector<Material>& materials) {
             new (self) NeoHookeanEnergy(std::move(mesh), materials);
           },
           "mesh"_a, "material"_a, "One material per region of the mesh (mesh.region_names order).")
      .def_prop_ro("material", &NeoHookeanEnergy::material, "The first region's material (the only one without regions).")
      .def_prop_ro("materials", &NeoHookeanEnergy::materials, "One material per region.")
      .def(
          "volume_ratios", [](const NeoHookeanEnergy& e, ConstRef<MatX3> x) { return e.volume_ratios(flatten(x)); },
          "positions"_a, "(m,) J = det F per element.")
      .def(
          "stresses",
          [](const NeoHookeanEnergy& e, ConstRef<MatX3> x) {
            const MatX P = e.stresses(flatten(x));
            // (m, 3, 3) row-major for numpy: P[e, i, j]
            Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor> out(P.rows(), 9);
            for (Index k = 0; k < P.rows(); ++k)
              for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) out(k, 3 * i + j) = P(k, i + 3 * j);
            return out;
          },
          "positions"_a, "(m, 9) first Piola-Kirchhoff stresses (Pa), row k = P_k flattened row-major.");

  nb::class_<GravityEnergy, Energy>(m, "GravityEnergy", "Gravity with lumped nodal masses rho V / 4 per corner.")
      .def("__init__",
           [](GravityEnergy* self, const TetMesh& mesh, double density, const Vec3& gravity) {
             new (self) GravityEnergy(mesh, density, gravity);
           },
           "mesh"_a, "density"_a, "gravity"_a = Vec3(0, 0, -9.81))
      .def("__init__",
           [](GravityEnergy* self, const TetMesh& mesh, const std::vector<double>& densities, const Vec3& gravity) {
             new (self) GravityEnergy(mesh, densities, gravity);
           },
           "mesh"_a, "density"_a, "gravity"_a = Vec3(0, 0, -9.81), "One density per region of the mesh (kg/m^3).")
      .def_prop_ro("nodal_masses", &GravityEnergy::nodal_masses, "(n,) kg")
      .def_prop_ro("gravity", &GravityEnergy::gravity, "(3,) m/s^2")
      .def_prop_ro("weight", &GravityEnergy::weight, "Total weight (N).");

  nb::class_<AnchorSprings, Energy>(m, "AnchorSprings",
                                    "Springs K/2 sum |x_i - t_i|^2 pulling nodes toward target points.")
      .def(nb::init<Index, ConstRef<VecXi>, ConstRef<MatX3>, double>(), "num_nodes"_a, "nodes"_a, "targets"_a,
           "stiffness"_a, "nodes: (k,) indices; targets: (k, 3) m; stiffness K in N/m.")
      .def("set_targets", &AnchorSprings::set_targets, "targets"_a, "Move the targets ((k, 3), m).")
      .def("set_stiffness", &AnchorSprings::set_stiffness, "stiffness"_a)
      .def_prop_ro("nodes", &AnchorSprings::nodes)
      .def_prop_ro("targets", &AnchorSprings::targets)
      .def_prop_ro("stiffness", &AnchorSprings::stiffness);

  nb::class_<StaticsProblem>(m, "StaticsProblem", "The mesh and the sum of its energy terms.")
      .def("__init__",
           [](StaticsProblem* self, std::shared_ptr<TetMesh> mesh) { new (self) StaticsProblem(std::move(mesh)); },
           "mesh"_a)
      .def("add_energy", &StaticsProblem::add_energy, "energy"_a)
      .def_prop_ro("energies", &StaticsProblem::energies)
      .def_prop_ro("num_dofs", &StaticsProblem::num_dofs)
      .def_prop_ro("reference_force", &StaticsProblem::reference_force,
                   "Force scale of the tolerances (N): the weight, else E h^2.")
      .def(
          "value", [](const StaticsProblem& p, ConstRef<MatX3> x) {
            return p.value(flat_positions(x, p.mesh().num_nodes(), "positions rows"));
          },
          "positions"_a, "Total energy (J).")
      .def(
          "gradient",
          [](const StaticsProblem& p, ConstRef<MatX3> x) {
            return to_positions(p.gradient(flat_positions(x, p.mesh().num_nodes(), "positions rows")));
          },
          "positions"_a, "dE/dx (n, 3) in N: minus the net nodal forces.")
      .def(
          "hessian",
          [](StaticsProblem& p, ConstRef<MatX3> x, bool project) {
            return full_symmetric(
                p.assemble_hessian(flat_positions(x, p.mesh().num_nodes(), "positions rows"), project).matrix());
          },
          "positions"_a, "project_psd"_a = false, "Total Hessian, symmetric scipy.sparse (3n x 3n).")
      .def(
          "is_admissible",
          [](const StaticsProblem& p, ConstRef<MatX3> x) {
            std::string why;
            const bool ok = p.is_admissible(flatten(x), &why);
            return std::make_pair(ok, why);
          },
          "positions"_a);

  nb::enum_<PsdProjection>(m, "PsdProjection", "When element Hessians are projected to PSD.")
      .value("NEVER", PsdProjection::NEVER)
      .value("ALWAYS", PsdProjection::ALWAYS)
      .value("AUTO", PsdProjection::AUTO);

  nb::enum_<StaticsStatus>(m, "StaticsStatus")
      .value("CONVERGED", StaticsStatus::CONVERGED)
      .value("MAX_ITERATIONS", StaticsStatus::MAX_ITERATIONS)
      .value("STAGNATED", StaticsStatus::STAGNATED)
      .value("INTERRUPTED", StaticsStatus::INTERRUPTED)
      .value("LINE_SEARCH_FAILED", StaticsStatus::LINE_SEARCH_FAILED)
      .value("LINEAR_SOLVE_FAILED", StaticsStatus::LINEAR_SOLVE_FAILED)
      .value("INVALID_START", StaticsStatus::INVALID_START)
      .value("UNSTABLE", StaticsStatus::UNSTABLE);

  nb::class_<StaticsOptions>(m, "StaticsOptions", "Options of the Newton statics solver.")
      .def(nb::init<>())
      .def_rw("relative_tolerance", &StaticsOptions::relative_tolerance,
              "Converged when max nodal force < relative_tolerance * reference force (weight).")
      .def_rw("max_iterations", &StaticsOptions::max_iterations)
      .def_rw("stagnation_window", &StaticsOptions::stagnation_window,
              "give up (STAGNATED) when, once the residual is 1000x below its start, the best residual has not\n"
              "halved over this many iterations; 0 disables")
      .def_rw("max_line_search_steps", &StaticsOptions::max_line_search_steps)
      .def_rw("armijo", &StaticsOptions::armijo)
      .def_rw("projection", &StaticsOptions::projection)
      .def_rw("reuse_factorization", &StaticsOptions::reuse_factorization,
              "Start a warm solve with the factorization held from the last one (when still valid).")
      .def_rw("chord_steps", &StaticsOptions::chord_steps,
              "Steps a solve may first take with the factorization of an earlier state's exact Hessian "
              "(0 disables).")
      .def_rw("chord_contraction", &StaticsOptions::chord_contraction,
              "Chord steps go on while each cuts the largest force by this factor or more.")
      .def_rw("final_chord_step", &StaticsOptions::final_chord_step,
              "Newton's last step with the previous iterate's factorization where the convergence so far says\n"
              "it reaches the tolerance (one factorization fewer in most solves).")
      .def_rw("krylov_iterations", &StaticsOptions::krylov_iterations,
              "Conjugate-gradient iterations a Newton step may take, preconditioned with the factorization of an\n"
              "earlier state's exact Hessian, before the solve falls back to factorizing (0 disables).")
      .def_rw("krylov_tolerance", &StaticsOptions::krylov_tolerance,
              "Those steps solve the Newton system to this fraction of the force (inexact Newton).")
      .def_rw("krylov_min_cost", &StaticsOptions::krylov_min_cost,
              "They are taken only where one factorization costs at least this many back-substitutions\n"
              "(StaticsSolver.factorization_cost; default 40: meshes of about 10k tets and more). 0: at any size.")
      .def_rw("keep_factorization", &StaticsOptions::keep_factorization,
              "Keep the exact factorizations at the two latest states where one was made (a second factor's\n"
              "memory), so a return to exactly one of them costs no factorization.")
      .def_rw("prediction_order", &StaticsOptions::prediction_order,
              "A scene's solve at new joint angles starts from the first-order (1) or second-order (2, default)\n"
              "prediction of the equilibrium there, from the factorization held at the current one.")
      .def_rw("adopt_contraction", &StaticsOptions::adopt_contraction,
              "An optimizer's accepted trial keeps the factorization made before its last Newton step where the\n"
              "chord correction there is at most this fraction of that step (no factorization at the solution);\n"
              "0 never.")
      .def_rw("linear_solver", &StaticsOptions::linear_solver,
              "'cholmod', 'cholmod_supernodal', 'cholmod_simplicial' or 'eigen'.");

  nb::class_<StaticsSummary>(m, "StaticsSummary", "Outcome of one statics solve; failure is a status.")
      .def_ro("status", &StaticsSummary::status)
      .def_ro("iterations", &StaticsSummary::iterations)
      .def_ro("factorizations", &StaticsSummary::factorizations)
      .def_ro("chord_steps", &StaticsSummary::chord_steps, "iterations made with an earlier factorization")
      .def_ro("krylov_steps", &StaticsSummary::krylov_steps,
              "iterations solved by conjugate gradients preconditioned with an earlier factorization")
      .def_ro("krylov_iterations", &StaticsSummary::krylov_iterations, "their conjugate-gradient iterations")
      .def_ro("residual", &StaticsSummary::residual, "Largest nodal force of free nodes (N).")
      .def_ro("tolerance", &StaticsSummary::tolerance, "Absolute force tolerance used (N).")
      .def_ro("energy", &StaticsSummary::energy, "Total energy (J).")
      .def_ro("time_seconds", &StaticsSummary::time_seconds)
      .def_ro("assembly_seconds", &StaticsSummary::assembly_seconds)
      .def_ro("factorization_seconds", &StaticsSummary::factorization_seconds)
      .def_ro("linear_solve_seconds", &StaticsSummary::linear_solve_seconds)
      .def_ro("line_search_seconds", &StaticsSummary::line_search_seconds)
      .def_ro("used_projection", &StaticsSummary::used_projection)
      .def_ro("residual_history", &StaticsSummary::residual_history)
      .def_ro("message", &StaticsSummary::message)
      .def_prop_ro("converged", &StaticsSummary::converged)
      .def("brief_report", &StaticsSummary::brief_report)
      .def("__repr__", [](const StaticsSummary& s) { return "StaticsSummary(" + s.brief_report() + ")"; });

  nb::class_<StaticsSolver>(m, "StaticsSolver",
                            "Newton's method with sparse Cholesky for the equilibrium of a StaticsProblem.\n"
                            "Keeps the last solution (warm start) and its Hessian factorization.")
      .def(nb::init<std::shared_ptr<StaticsProblem>, const StaticsOptions&>(), "problem"_a,
           "options"_a = StaticsOptions{})
      .def(
          "solve",
          [](StaticsSolver& s, std::optional<MatX3> start) {
            nb::gil_scoped_release release;
            return start ? s.solve(*start) : s.solve();
          },
          "start"_a = nb::none(),
          "Solve from start ((n, 3), m) or, when None, from the last solution. Returns a StaticsSummary.")
      .def_prop_ro(
          "positions", [](const StaticsSolver& s) { return to_positions(s.positions()); },
          "(n, 3) current positions (m): the last solution, never NaN.")
      .def("set_positions", &StaticsSolver::set_positions, "positions"_a)
      .def("set_fixed_nodes", &StaticsSolver::set_fixed_nodes, "nodes"_a, "positions"_a,
           "Hold nodes (k,) at positions (k, 3) (Dirichlet conditions).")
      .def("clear_fixed_nodes", &StaticsSolver::clear_fixed_nodes)
      .def_prop_ro("fixed_nodes", &StaticsSolver::fixed_nodes)
      .def_prop_rw("options", &StaticsSolver::options, &StaticsSolver::set_options)
      .def_prop_ro("linear_solver", [](const StaticsSolver& s) { return s.linear_solver().describe(); })
      .def_prop_ro("factorization_cost", [](const StaticsSolver& s) { return s.linear_solver().factorization_cost(); },
                   "What one factorization costs in back-substitutions (flops over 4 nnz(L)); 0 while not known.")
      .def("has_exact_factorization", &StaticsSolver::has_exact_factorization)
      .def("adopt_factorization", &StaticsSolver::adopt_factorization,
           "After a deferred converged solve: take the factorization made before its last Newton step as the\n"
           "solution's where the chord correction is small (StaticsOptions.adopt_contraction). True if adopted.")
      .def_prop_rw("accept_adopted", &StaticsSolver::accepts_adopted, &StaticsSolver::set_accept_adopted,
                   "While True (an optimizer's run), an adopted factorization counts as the exact one at its state.")
      .def_prop_ro("factorization_adopted", &StaticsSolver::factorization_adopted,
                   "The held factorization was adopted from the iterate before the last step (see adopt_contraction).")
      .def_prop_ro("last_adoption_contraction", &StaticsSolver::last_adoption_contraction,
                   "The contraction the last adoption attempt measured (NaN if there was nothing to adopt).")
      .def("factorize_exact_hessian", &StaticsSolver::factorize_exact_hessian,
           nb::call_guard<nb::gil_scoped_release>())
      .def("solve_with_hessian", &StaticsSolver::solve_with_hessian, "rhs"_a,
           nb::call_guard<nb::gil_scoped_release>(),
           "Solve H y = rhs (3n x k) with the factorization at the current positions.");

  m.def("available_linear_solvers", &available_linear_solvers);
  m.def("default_linear_solver", &default_linear_solver);
  m.def("serial_openmp_regions", &serial_openmp_regions,
        "OpenMP regions (CHOLMOD's, pliant's) run directly on the calling thread so far because they would "
        "have had one thread: they skip the runtime's team set-up and its barrier's system call.");
  m.def("serial_openmp_shortcut", &serial_openmp_shortcut,
        "Whether such regions skip the OpenMP runtime in this process (the runtime is called for the others).");
}

}  // namespace pliant::bindings
