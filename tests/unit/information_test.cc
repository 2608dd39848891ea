#include "common/graph/information.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

namespace tether::graph {
namespace {

TEST(Information, NearestPositiveDefiniteKeepsPdMatricesAndFixesOthers) {
  Eigen::MatrixXd pd(3, 3);
  pd << 4, 1, 0, 1, 3, 0, 0, 0, 2;
  EXPECT_TRUE(NearestPositiveDefinite(pd).isApprox(pd, 1e-12));

  Eigen::MatrixXd indefinite(2, 2);
  indefinite << 1, 2, 2, 1;  // eigenvalues 3 and -1
  const Eigen::MatrixXd fixed = NearestPositiveDefinite(indefinite);
  EXPECT_GT(MinEigenvalue(fixed), 0.0);
  // Clipping -1 to the floor leaves the eigenvector of 3 untouched: 3 v v^T + floor u u^T.
  Eigen::MatrixXd expected(2, 2);
  expected << 1.5, 1.5, 1.5, 1.5;
  EXPECT_TRUE(fixed.isApprox(expected, 1e-5));
}

TEST(Information, IsotropicSubstitutionFollowsReferenceFormulas) {
  PoseGraph g;
  Edge e3;
  e3.information = Eigen::MatrixXd::Zero(6, 6);
  e3.information.diagonal() << 1, 2, 4, 10, 20, 40;
  Edge e2;
  e2.planar = true;
  e2.information = Eigen::MatrixXd::Zero(3, 3);
  e2.information.diagonal() << 2, 4, 7;
  g.edges = {e3, e2};
  SubstituteIsotropicInformation(&g);
  const double tau3 = 3.0 / (1.0 + 0.5 + 0.25);
  const double kappa3 = 3.0 / (2.0 * (0.1 + 0.05 + 0.025));
  EXPECT_NEAR(g.edges[0].information(0, 0), tau3, 1e-12);
  EXPECT_NEAR(g.edges[0].information(5, 5), 8.0 * kappa3, 1e-12);
  EXPECT_EQ(g.edges[0].information(0, 1), 0.0);
  const double tau2 = 2.0 / (0.5 + 0.25);
  EXPECT_NEAR(g.edges[1].information(1, 1), tau2, 1e-12);
  EXPECT_NEAR(g.edges[1].information(2, 2), 14.0, 1e-12);
}

TEST(Information, ValidateEdgeRejectsBadContent) {
  Edge e;
  e.id = 1;
  e.from_id = 0;
  e.to_id = 1;
  e.information = Eigen::MatrixXd::Identity(6, 6);
  EXPECT_TRUE(ValidateEdgeContent(e).ok());

  Edge self = e;
  self.to_id = 0;
  EXPECT_FALSE(ValidateEdgeContent(self).ok());

  Edge asymmetric = e;
  asymmetric.information(0, 1) = 0.5;
  EXPECT_FALSE(ValidateEdgeContent(asymmetric).ok());

  Edge indefinite = e;
  indefinite.information(2, 2) = -1.0;
  EXPECT_FALSE(ValidateEdgeContent(indefinite).ok());

  Edge not_finite = e;
  not_finite.T_from_to.translation.x() = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(ValidateEdgeContent(not_finite).ok());

  Edge wrong_size = e;
  wrong_size.information = Eigen::MatrixXd::Identity(3, 3);
  EXPECT_FALSE(ValidateEdgeContent(wrong_size).ok());

  Edge prior = e;
  prior.kind = EdgeKind::kPrior;
  EXPECT_FALSE(ValidateEdgeContent(prior).ok()) << "a prior must have from == to";
  prior.to_id = 0;
  EXPECT_TRUE(ValidateEdgeContent(prior).ok());
}

}  // namespace
}  // namespace tether::graph
