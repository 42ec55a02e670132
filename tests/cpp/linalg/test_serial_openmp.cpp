#include "linalg/held_box_stiffness.hpp"

#include <gtest/gtest.h>

#include <pliant/common/config.hpp>
#include <pliant/linalg/linear_solver.hpp>
#include <pliant/linalg/serial_openmp.hpp>

#include <algorithm>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace pliant {
namespace {

#ifdef _OPENMP
TEST(SerialOpenMpTest, OneThreadRegionsRunDirectlyAndStillCoverTheirLoop) {
  volatile bool parallel = false;  // an `if` clause known only at run time, as CHOLMOD's
  std::vector<int> seen(1000, 0);
  int threads = -1, thread = -1;
  const long before = serial_openmp_regions();
#pragma omp parallel if (parallel)
  {
    threads = omp_get_num_threads();
    thread = omp_get_thread_num();
#pragma omp for schedule(dynamic, 7)
    for (int i = 0; i < 1000; ++i) seen[i] += 1;
#pragma omp barrier
  }
  EXPECT_TRUE(serial_openmp_shortcut());
  EXPECT_EQ(serial_openmp_regions(), before + 1);
  EXPECT_EQ(threads, 1);
  EXPECT_EQ(thread, 0);
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int s) { return s == 1; }));
}

TEST(SerialOpenMpTest, RegionsWithThreadsAndNestedOnesKeepTheirTeams) {
  const long before = serial_openmp_regions();
  std::vector<int> outer_threads(2, 0), inner_sizes(2, 0);
  std::vector<std::vector<int>> inner(2, std::vector<int>(100, 0));
#pragma omp parallel num_threads(2)
  {
    const int t = omp_get_thread_num();
    outer_threads[t] = omp_get_num_threads();
    // a one-thread region inside an active one is left to the runtime: run directly, its
    // thread number and team size would be the outer team's and it would cover only a share
#pragma omp parallel for num_threads(1)
    for (int i = 0; i < 100; ++i) {
      inner[t][i] += 1;
      if (i == 0) inner_sizes[t] = omp_get_num_threads();
    }
  }
  EXPECT_EQ(serial_openmp_regions(), before);  // neither region was taken directly
  EXPECT_EQ(outer_threads[0], 2);
  for (int t = 0; t < 2; ++t) {
    EXPECT_EQ(inner_sizes[t], 1);
    EXPECT_TRUE(std::all_of(inner[t].begin(), inner[t].end(), [](int s) { return s == 1; })) << t;
  }
}

#if PLIANT_WITH_CHOLMOD
TEST(SerialOpenMpTest, CholmodsSerialRegionsTakeTheShortcut) {
  const BlockAssembler H = testing::held_box_stiffness({20, 4, 4}, 1e3);
  auto solver = make_linear_solver("cholmod_supernodal");
  solver->analyze_pattern(H.matrix());
  const long before = serial_openmp_regions();
  ASSERT_TRUE(solver->factorize(H.matrix()));
  EXPECT_GT(serial_openmp_regions(), before + 10);  // its per-supernode regions, one thread each
  const VecX b = VecX::Ones(H.matrix().rows());
  const VecX y = solver->solve(b).col(0);
  EXPECT_LT((H.matrix().selfadjointView<Eigen::Upper>() * y - b).norm(), 1e-8 * b.norm());
}
#endif  // PLIANT_WITH_CHOLMOD
#endif  // _OPENMP

}  // namespace
}  // namespace pliant
