#include "server/solver/factor_density.h"

#include <gtest/gtest.h>

namespace tether::solver {
namespace {

// Fill-free orderings exist for trees, and the minimum-degree family finds them: L has the
// diagonal and one entry per edge.
TEST(FactorDensity, ATreeFactorsWithoutFill) {
  const int n = 200;
  std::vector<std::pair<int, int>> chain, star;
  for (int i = 1; i < n; ++i) {
    chain.emplace_back(i - 1, i);
    star.emplace_back(0, i);
  }
  for (const auto& pairs : {chain, star}) {
    const FactorDensity d = PredictFactorDensity(n, pairs);
    EXPECT_EQ(d.factor_blocks, static_cast<size_t>(2 * n - 1));
    // n - 1 columns of two entries and the last of one: sum c^2 / sum c.
    EXPECT_NEAR(d.work_per_entry, (4.0 * (n - 1) + 1.0) / (2.0 * n - 1.0), 1e-12);
  }
}

// Eliminating a cycle's nodes one by one joins the two neighbours: n - 3 fill entries in all.
TEST(FactorDensity, ACycleFillsOneEntryPerEliminatedNode) {
  const int n = 100;
  std::vector<std::pair<int, int>> cycle;
  for (int i = 0; i < n; ++i) cycle.emplace_back(i, (i + 1) % n);
  EXPECT_EQ(PredictFactorDensity(n, cycle).factor_blocks, static_cast<size_t>(3 * n - 3));
}

// A clique is dense under any ordering; repeated and reversed pairs count once.
TEST(FactorDensity, ACliqueIsDenseWhateverTheOrder) {
  const int m = 30;
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j)
      if (i != j) pairs.emplace_back(i, j);
  const FactorDensity d = PredictFactorDensity(m, pairs);
  EXPECT_EQ(d.factor_blocks, static_cast<size_t>(m * (m + 1) / 2));
  // Column counts m, m-1, ..., 1.
  double sum = 0, sum_sq = 0;
  for (int c = 1; c <= m; ++c) {
    sum += c;
    sum_sq += static_cast<double>(c) * c;
  }
  EXPECT_NEAR(d.work_per_entry, sum_sq / sum, 1e-12);
  EXPECT_EQ(PredictFactorDensity(0, {}).factor_blocks, 0u);
}

}  // namespace
}  // namespace tether::solver
