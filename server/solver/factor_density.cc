#include "server/solver/factor_density.h"

#include <algorithm>

#include <Eigen/OrderingMethods>
#include <Eigen/SparseCore>

namespace tether::solver {

FactorDensity PredictFactorDensity(size_t node_count, const std::vector<std::pair<int, int>>& pairs) {
  FactorDensity density;
  const int n = static_cast<int>(node_count);
  if (n == 0) return density;
  // The symmetric block pattern, both triangles and the diagonal, as AMD expects.
  std::vector<Eigen::Triplet<double>> entries;
  entries.reserve(2 * pairs.size() + node_count);
  for (int i = 0; i < n; ++i) entries.emplace_back(i, i, 1.0);
  for (const auto& [i, j] : pairs) {
    if (i == j) continue;
    entries.emplace_back(i, j, 1.0);
    entries.emplace_back(j, i, 1.0);
  }
  Eigen::SparseMatrix<double> pattern(n, n);
  pattern.setFromTriplets(entries.begin(), entries.end());
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> permutation;
  Eigen::AMDOrdering<int> amd;
  amd(pattern, permutation);  // indices()[new] = old (Eigen's SimplicialCholesky inverts it)
  const auto& old_of = permutation.indices();
  std::vector<int> new_of(n);
  for (int i = 0; i < n; ++i) new_of[old_of[i]] = i;

  // Row k of L has an entry in column j < k for every j on the elimination-tree paths from
  // the nonzeros A(k, i), i < k, up to k. Walking them with a mark per row builds the tree and
  // counts the columns at once.
  std::vector<int> parent(n, -1), mark(n, -1), column_count(n, 1);
  for (int k = 0; k < n; ++k) {
    mark[k] = k;
    for (Eigen::SparseMatrix<double>::InnerIterator it(pattern, old_of[k]); it; ++it) {
      int i = new_of[it.row()];
      if (i >= k) continue;
      for (; mark[i] != k; i = parent[i]) {
        if (parent[i] == -1) parent[i] = k;
        mark[i] = k;
        ++column_count[i];  // L(k, i) is an entry
      }
    }
  }
  double entries_of_l = 0.0, work = 0.0;
  for (int c : column_count) {
    entries_of_l += c;
    work += static_cast<double>(c) * c;
  }
  density.factor_blocks = static_cast<size_t>(entries_of_l);
  density.work_per_entry = work / entries_of_l;
  return density;
}

FactorDensity PredictFactorDensity(const graph::PoseGraph& graph,
                                   const std::function<bool(const graph::Edge&)>& include) {
  std::vector<std::pair<int, int>> pairs;
  pairs.reserve(graph.edges.size());
  for (const graph::Edge& e : graph.edges) {
    if (e.kind == graph::EdgeKind::kPrior || !include(e)) continue;
    pairs.emplace_back(static_cast<int>(graph.node_index.at(e.from_id)), static_cast<int>(graph.node_index.at(e.to_id)));
  }
  return PredictFactorDensity(graph.nodes.size(), pairs);
}

}  // namespace tether::solver
