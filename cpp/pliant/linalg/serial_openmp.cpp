#include "serial_openmp.hpp"

#include <atomic>

#ifdef _OPENMP
#include <omp.h>
#include <dlfcn.h>
#endif

namespace pliant {
namespace {
std::atomic<long> direct_regions{0};
std::atomic<bool> resolved_runtime{false};
}  // namespace

long serial_openmp_regions() { return direct_regions.load(std::memory_order_relaxed); }
bool serial_openmp_shortcut() { return resolved_runtime.load(std::memory_order_relaxed); }

}  // namespace pliant

#ifdef _OPENMP
// GCC compiles every `#pragma omp parallel` into a call of libgomp's GOMP_parallel, which sets up
// a team even for a region that gets one thread, and ends it with a barrier whose futex wake is a
// system call. Debian's CHOLMOD opens such regions for each supernode of a factorization (about
// 320 per factorization of the default 1458-tet bar, with an `if` clause that is false, or
// serialised by cholmod_solver.cpp's SerialOpenMpScope): 20 % of the CPU time of a Fig. 5 solve.
// This definition takes their calls (it comes first in the lookup scope of the libraries this
// module loads, CHOLMOD among them) and runs a region that would have one thread directly, which
// OpenMP defines to be equivalent: outside any active region, omp_get_thread_num() is 0 and
// omp_get_num_threads() 1 either way, and orphaned work-sharing constructs and barriers inside it
// behave as in a team of one. Every other region goes to the runtime's GOMP_parallel. Where
// another definition wins (the runtime loaded globally before this module), nothing changes.
extern "C" __attribute__((visibility("default"))) void GOMP_parallel(void (*fn)(void*), void* data,
                                                                    unsigned num_threads, unsigned flags) {
  using Parallel = void (*)(void (*)(void*), void*, unsigned, unsigned);
  static const Parallel runtime = [] {
    void* f = dlsym(RTLD_NEXT, "GOMP_parallel");
    if (f == nullptr) {
      if (void* gomp = dlopen("libgomp.so.1", RTLD_NOW | RTLD_NOLOAD)) f = dlsym(gomp, "GOMP_parallel");
    }
    pliant::resolved_runtime.store(f != nullptr, std::memory_order_relaxed);
    return reinterpret_cast<Parallel>(f);
  }();
  // one thread: the `if` clause was false or num_threads(1), or no region may be active; never
  // inside an active region, where the thread numbers would be the enclosing team's
  const bool one_thread =
      omp_get_active_level() == 0 && (num_threads == 1 || omp_get_max_active_levels() == 0);
  if (one_thread || runtime == nullptr) {  // without the runtime's entry, serial is still correct
    pliant::direct_regions.fetch_add(1, std::memory_order_relaxed);
    fn(data);
    return;
  }
  runtime(fn, data, num_threads, flags);
}
#endif
