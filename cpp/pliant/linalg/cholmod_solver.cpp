#include "cholmod_solver.hpp"

#include <pliant/common/errors.hpp>

#include <cstring>
#include <sstream>
#include <string>

#ifdef _OPENMP
#include <omp.h>
#endif
#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <mutex>
#include <shared_mutex>
#include <thread>

namespace pliant {
namespace {

// Debian's CHOLMOD opens OpenMP regions with a fixed thread count in its supernodal kernels;
// on a 2-core machine the oversubscribed, short regions made factorizations 5x slower (1.5 ms
// -> 7 ms on the default bar). Our callers parallelise at a coarser level, so keep CHOLMOD's
// regions on the calling thread for the duration of a call and restore the setting afterwards.
// Those regions, and the ones whose `if` clause is false, then skip the OpenMP runtime entirely
// (serial_openmp.cpp).
class SerialOpenMpScope {
 public:
  SerialOpenMpScope() {
#ifdef _OPENMP
    saved_ = omp_get_max_active_levels();
    omp_set_max_active_levels(0);
#endif
  }
  ~SerialOpenMpScope() {
#ifdef _OPENMP
    omp_set_max_active_levels(saved_);
#endif
  }
  SerialOpenMpScope(const SerialOpenMpScope&) = delete;
  SerialOpenMpScope& operator=(const SerialOpenMpScope&) = delete;

 private:
  int saved_ = 0;
};

// The BLAS under CHOLMOD may be a threaded OpenBLAS, whose idle threads spin (sched_yield)
// between the many small dense updates of a supernodal factorization: on 2 cores that cost more
// than it gained on small factorizations; on a fine mesh it gains on an idle machine and loses
// twice over on a busy one (93k tets: 1.96 -> 1.51 s idle, 1.56 -> 3.28 s with the other core
// busy). So BLAS runs on one thread unless PLIANT_BLAS_THREADS says otherwise: a number fixes
// it for every factorization; "auto" gives factorizations of at least kParallelBlasFlops every
// core. The count is process-wide (openblas_set_num_threads) and changing it while another
// thread is inside BLAS is not safe, so such a factorization takes the BLAS exclusively (no
// other CHOLMOD call of the process in flight), raises the count for its duration and lowers
// it again; every other factorization and solve shares the lock. Only the system OpenBLAS is
// affected (numpy's bundled copy has its own symbols).
using SetThreads = void (*)(int);

struct BlasThreads {
  SetThreads set = nullptr;
  int fixed = 1;  // PLIANT_BLAS_THREADS, or 0 for "auto": chosen by size
  int cores = 1;
  std::shared_mutex in_use;
  BlasThreads() {
    set = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
    if (const char* env = std::getenv("PLIANT_BLAS_THREADS"))
      fixed = std::string(env) == "auto" ? 0 : std::max(1, std::atoi(env));
    cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    if (set != nullptr) set(fixed > 0 ? fixed : 1);
  }
};

BlasThreads& blas() {
  static BlasThreads b;
  return b;
}

}  // namespace

CholmodSolver::CholmodSolver(Mode mode) : mode_(mode) {
  blas();
  cholmod_start(&common_);
  common_.print = 0;  // statuses are reported through our Summary, not stdout
  common_.error_handler = nullptr;
  common_.quick_return_if_not_posdef = 1;
  common_.supernodal = (mode == Mode::SUPERNODAL)   ? CHOLMOD_SUPERNODAL
                       : (mode == Mode::SIMPLICIAL) ? CHOLMOD_SIMPLICIAL
                                                    : CHOLMOD_AUTO;
  common_.final_ll = 1;  // keep LL' so solves need no diagonal scaling pass
  common_.useGPU = 0;
}

CholmodSolver::~CholmodSolver() {
  if (factor_ != nullptr) cholmod_free_factor(&factor_, &common_);
  cholmod_finish(&common_);
}

std::string CholmodSolver::name() const {
  switch (mode_) {
    case Mode::SUPERNODAL: return "cholmod_supernodal";
    case Mode::SIMPLICIAL: return "cholmod_simplicial";
    default: return "cholmod";
  }
}

cholmod_sparse CholmodSolver::view(const SparseMatrix& upper) const {
  if (!upper.isCompressed()) throw std::logic_error("CholmodSolver: matrix must be compressed");
  cholmod_sparse A;
  std::memset(&A, 0, sizeof(A));
  A.nrow = static_cast<size_t>(upper.rows());
  A.ncol = static_cast<size_t>(upper.cols());
  A.nzmax = static_cast<size_t>(upper.nonZeros());
  A.p = const_cast<int*>(upper.outerIndexPtr());
  A.i = const_cast<int*>(upper.innerIndexPtr());
  A.x = const_cast<double*>(upper.valuePtr());
  A.stype = 1;  // upper triangle stored
  A.itype = CHOLMOD_INT;
  A.xtype = CHOLMOD_REAL;
  A.dtype = CHOLMOD_DOUBLE;
  A.sorted = 1;
  A.packed = 1;
  return A;
}

void CholmodSolver::analyze_pattern(const SparseMatrix& upper) {
  if (factor_ != nullptr) cholmod_free_factor(&factor_, &common_);
  ok_ = false;
  cholmod_sparse A = view(upper);
  SerialOpenMpScope serial;
  factor_ = cholmod_analyze(&A, &common_);
  if (factor_ == nullptr)
    throw std::runtime_error("CHOLMOD analysis failed (status " + std::to_string(common_.status) + ")");
  const BlasThreads& b = blas();
  blas_threads_ = b.fixed > 0 ? b.fixed : (b.set != nullptr && common_.fl >= kParallelBlasFlops ? b.cores : 1);
}

bool CholmodSolver::factorize(const SparseMatrix& upper) {
  if (factor_ == nullptr) throw std::logic_error("CholmodSolver::factorize before analyze_pattern");
  cholmod_sparse A = view(upper);
  SerialOpenMpScope serial;
  BlasThreads& b = blas();
  int done = 0;
  if (b.fixed == 0 && blas_threads_ > 1) {
    std::unique_lock<std::shared_mutex> alone(b.in_use);
    b.set(blas_threads_);
    done = cholmod_factorize(&A, factor_, &common_);
    b.set(1);
  } else {
    std::shared_lock<std::shared_mutex> shared(b.in_use);
    done = cholmod_factorize(&A, factor_, &common_);
  }
  ok_ = done != 0 && common_.status == CHOLMOD_OK && factor_->minor == factor_->n;
  return ok_;
}

MatX CholmodSolver::solve(ConstRef<MatX> rhs) const {
  if (!ok_) throw std::logic_error("CholmodSolver::solve without a successful factorization");
  MatX b = rhs;  // contiguous column-major copy CHOLMOD can read
  cholmod_dense B;
  std::memset(&B, 0, sizeof(B));
  B.nrow = static_cast<size_t>(b.rows());
  B.ncol = static_cast<size_t>(b.cols());
  B.nzmax = B.nrow * B.ncol;
  B.d = B.nrow;
  B.x = b.data();
  B.xtype = CHOLMOD_REAL;
  B.dtype = CHOLMOD_DOUBLE;
  SerialOpenMpScope serial;
  std::shared_lock<std::shared_mutex> shared(blas().in_use);
  cholmod_dense* X = cholmod_solve(CHOLMOD_A, factor_, &B, &common_);
  if (X == nullptr) throw std::runtime_error("CHOLMOD solve failed (status " + std::to_string(common_.status) + ")");
  MatX out = Eigen::Map<MatX>(static_cast<double*>(X->x), b.rows(), b.cols());
  cholmod_free_dense(&X, &common_);
  return out;
}

std::unique_ptr<LinearSolver> CholmodSolver::twin(const SparseMatrix& upper) const {
  auto t = std::make_unique<CholmodSolver>(mode_);
  if (factor_ == nullptr) {
    t->analyze_pattern(upper);
    return t;
  }
  {
    SerialOpenMpScope serial;
    t->factor_ = cholmod_copy_factor(factor_, &t->common_);
  }
  if (t->factor_ == nullptr)
    throw std::runtime_error("CHOLMOD could not copy a factor (status " + std::to_string(t->common_.status) + ")");
  t->ok_ = ok_;
  t->blas_threads_ = blas_threads_;
  t->common_.fl = common_.fl;  // the analysis' figures, for describe()
  t->common_.lnz = common_.lnz;
  return t;
}

double CholmodSolver::factorization_cost() const {
  return factor_ != nullptr && common_.lnz > 0 ? common_.fl / (4.0 * common_.lnz) : 0.0;
}

std::string CholmodSolver::describe() const {
  std::ostringstream s;
  s << "CHOLMOD " << (factor_ != nullptr && factor_->is_super ? "supernodal" : "simplicial") << " LL'";
  if (factor_ != nullptr) s << ", ordering " << (factor_->ordering == CHOLMOD_METIS ? "METIS" : "AMD");
  s << ", nnz(L) " << static_cast<long long>(common_.lnz) << ", " << common_.fl / 1e6 << " Mflop, BLAS threads "
    << blas_threads_;
  return s.str();
}

}  // namespace pliant
