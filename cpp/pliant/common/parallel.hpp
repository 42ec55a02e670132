#pragma once
/// @file
/// Element loops over all cores with results that do not depend on the number of threads: work
/// is cut into fixed blocks (never into one share per thread), each block is computed on its
/// own, and whatever is summed or scattered is combined afterwards in block order.

#include <pliant/common/types.hpp>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <stdexcept>
#include <string>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace pliant {

/// Elements per block of an element loop.
constexpr Index kElementBlock = 1024;
/// Loops over fewer elements stay on the calling thread: forking a team costs more than it saves
/// on small meshes (the default 1458-tet bar).
constexpr Index kMinParallelElements = 4096;

namespace detail {
inline std::atomic<int>& element_thread_setting() {
  static std::atomic<int> n{[] {
    const char* env = std::getenv("PLIANT_THREADS");
    if (env != nullptr && std::atoi(env) >= 1) return std::atoi(env);
#ifdef _OPENMP
    return std::max(1, omp_get_num_procs());
#else
    return 1;
#endif
  }()};
  return n;
}
}  // namespace detail

/// Threads for element loops: PLIANT_THREADS if set (>= 1), else every core.
inline int element_threads() { return detail::element_thread_setting().load(std::memory_order_relaxed); }
/// Change it for the whole process (e.g. 1 while other work keeps the cores busy). Results do
/// not depend on it. @throws std::invalid_argument unless n >= 1.
inline void set_element_threads(int n) {
  if (n < 1) throw std::invalid_argument("set_element_threads: need at least 1 thread, got " + std::to_string(n));
  detail::element_thread_setting().store(n, std::memory_order_relaxed);
}

/// Call f(block, begin, end) for each block of [0, n), blocks in parallel when n is large enough.
/// f must only write what belongs to its block.
template <class F>
void for_each_block(Index n, Index block, F&& f) {
  const Index blocks = (n + block - 1) / block;
  const int threads = n >= kMinParallelElements ? std::min<int>(element_threads(), static_cast<int>(blocks)) : 1;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
#endif
  for (Index b = 0; b < blocks; ++b) f(b, b * block, std::min(n, (b + 1) * block));
  (void)threads;
}

}  // namespace pliant
