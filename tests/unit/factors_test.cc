#include "server/solver/factors.h"

#include <gtest/gtest.h>

#include <memory>
#include <random>

namespace tether::solver {
namespace {

Eigen::MatrixXd RandomInformation(int dim, std::mt19937* rng) {
  std::normal_distribution<double> normal;
  Eigen::MatrixXd A(dim, dim);
  for (int i = 0; i < A.size(); ++i) A.data()[i] = normal(*rng);
  return A * A.transpose() + Eigen::MatrixXd::Identity(dim, dim);  // SPD, not diagonal
}

Pose3 RandomPose(std::mt19937* rng) {
  std::normal_distribution<double> normal;
  Eigen::Quaterniond q(normal(*rng), normal(*rng), normal(*rng), normal(*rng));
  return Pose3{q.normalized(), Eigen::Vector3d(normal(*rng), normal(*rng), normal(*rng))};
}

std::array<double, 7> Block(const Pose3& T) {
  return {T.translation.x(), T.translation.y(), T.translation.z(), T.rotation.x(),
          T.rotation.y(),    T.rotation.z(),    T.rotation.w()};
}

Eigen::VectorXd Evaluate(const ceres::CostFunction& cost, std::vector<double*> params,
                         std::vector<double*> jacobians = {}) {
  Eigen::VectorXd r(cost.num_residuals());
  EXPECT_TRUE(cost.Evaluate(params.data(), r.data(), jacobians.empty() ? nullptr : jacobians.data()));
  return r;
}

// Central differences of the residual with respect to each ambient coordinate.
Eigen::MatrixXd NumericJacobian(const ceres::CostFunction& cost, std::vector<double*> params,
                                size_t which, int size) {
  Eigen::MatrixXd J(cost.num_residuals(), size);
  const double h = 1e-6;
  for (int k = 0; k < size; ++k) {
    const double saved = params[which][k];
    params[which][k] = saved + h;
    const Eigen::VectorXd plus = Evaluate(cost, params);
    params[which][k] = saved - h;
    const Eigen::VectorXd minus = Evaluate(cost, params);
    params[which][k] = saved;
    J.col(k) = (plus - minus) / (2 * h);
  }
  return J;
}

TEST(Se3BetweenCost, ZeroAtTruthAndChi2MatchesG2oError) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const Pose3 a = RandomPose(&rng), b = RandomPose(&rng);
    const Eigen::MatrixXd info = RandomInformation(6, &rng);
    auto a_block = Block(a), b_block = Block(b);
    std::unique_ptr<ceres::CostFunction> at_truth(NewSe3BetweenCost(a.Inverse() * b, info));
    EXPECT_LT(Evaluate(*at_truth, {a_block.data(), b_block.data()}).norm(), 1e-12);

    const Pose3 z = RandomPose(&rng);
    std::unique_ptr<ceres::CostFunction> cost(NewSe3BetweenCost(z, info));
    const Eigen::VectorXd r = Evaluate(*cost, {a_block.data(), b_block.data()});
    const Vector6d e = G2oSe3Error(z.Inverse() * (a.Inverse() * b));
    EXPECT_NEAR(r.squaredNorm(), e.dot(info * e), 1e-9 * (1 + e.dot(info * e)));
  }
}

// Central differences of the residual along each tangent direction of the SE(3) manifold.
Eigen::MatrixXd NumericTangentJacobian(const ceres::CostFunction& cost,
                                       std::vector<double*> params, size_t which) {
  std::unique_ptr<ceres::Manifold> manifold(NewSe3TangentManifold());
  Eigen::MatrixXd J(cost.num_residuals(), 6);
  const double h = 1e-6;
  const std::array<double, 7> saved = [&] {
    std::array<double, 7> x;
    std::copy(params[which], params[which] + 7, x.begin());
    return x;
  }();
  for (int k = 0; k < 6; ++k) {
    double delta[6] = {0, 0, 0, 0, 0, 0};
    std::array<double, 7> moved;
    delta[k] = h;
    manifold->Plus(saved.data(), delta, moved.data());
    std::copy(moved.begin(), moved.end(), params[which]);
    const Eigen::VectorXd plus = Evaluate(cost, params);
    delta[k] = -h;
    manifold->Plus(saved.data(), delta, moved.data());
    std::copy(moved.begin(), moved.end(), params[which]);
    const Eigen::VectorXd minus = Evaluate(cost, params);
    J.col(k) = (plus - minus) / (2 * h);
  }
  std::copy(saved.begin(), saved.end(), params[which]);
  return J;
}

TEST(Se3BetweenCost, AnalyticTangentJacobianMatchesNumeric) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    const Pose3 a = RandomPose(&rng), b = RandomPose(&rng);
    // Measurements near and far from the estimate, both signs of q_delta.w.
    const Pose3 z = trial % 2 ? RandomPose(&rng) : a.Inverse() * b * RandomPose(&rng);
    std::unique_ptr<ceres::CostFunction> cost(NewSe3BetweenCost(z, RandomInformation(6, &rng)));
    auto a_block = Block(a), b_block = Block(b);
    Eigen::Matrix<double, 6, 7, Eigen::RowMajor> Ja, Jb;
    Evaluate(*cost, {a_block.data(), b_block.data()}, {Ja.data(), Jb.data()});
    const Eigen::MatrixXd Na = NumericTangentJacobian(*cost, {a_block.data(), b_block.data()}, 0);
    const Eigen::MatrixXd Nb = NumericTangentJacobian(*cost, {a_block.data(), b_block.data()}, 1);
    EXPECT_LT((Ja.leftCols<6>() - Na).norm(), 1e-5 * (1 + Na.norm())) << "trial " << trial;
    EXPECT_LT((Jb.leftCols<6>() - Nb).norm(), 1e-5 * (1 + Nb.norm())) << "trial " << trial;
    EXPECT_EQ(Ja.col(6).norm(), 0.0);
  }
}

TEST(Se3BetweenCost, AnalyticAndAutoDiffResidualsAgreeAndAutoDiffMatchesNumeric) {
  std::mt19937 rng(13);
  for (int trial = 0; trial < 10; ++trial) {
    const Pose3 a = RandomPose(&rng), b = RandomPose(&rng), z = RandomPose(&rng);
    const Eigen::MatrixXd info = RandomInformation(6, &rng);
    std::unique_ptr<ceres::CostFunction> analytic(NewSe3BetweenCost(z, info));
    std::unique_ptr<ceres::CostFunction> autodiff(NewSe3BetweenCostAutoDiff(z, info));
    auto a_block = Block(a), b_block = Block(b);
    const Eigen::VectorXd ra = Evaluate(*analytic, {a_block.data(), b_block.data()});
    const Eigen::VectorXd rd = Evaluate(*autodiff, {a_block.data(), b_block.data()});
    EXPECT_LT((ra - rd).norm(), 1e-12 * (1 + ra.norm()));
    Eigen::Matrix<double, 6, 7, Eigen::RowMajor> Ja, Jb;
    Evaluate(*autodiff, {a_block.data(), b_block.data()}, {Ja.data(), Jb.data()});
    const Eigen::MatrixXd Na = NumericJacobian(*autodiff, {a_block.data(), b_block.data()}, 0, 7);
    EXPECT_LT((Ja - Na).norm(), 1e-5 * (1 + Na.norm()));
  }
}

TEST(Se3TangentManifold, PlusThenMinusIsIdentity) {
  std::mt19937 rng(17);
  std::unique_ptr<ceres::Manifold> manifold(NewSe3TangentManifold());
  auto x = Block(RandomPose(&rng));
  const double delta[6] = {0.1, -0.2, 0.3, 0.4, -0.5, 0.6};
  std::array<double, 7> y;
  double back[6];
  ASSERT_TRUE(manifold->Plus(x.data(), delta, y.data()));
  ASSERT_TRUE(manifold->Minus(y.data(), x.data(), back));
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(back[k], delta[k], 1e-12);
}

TEST(Se2BetweenCost, ZeroAtTruthChi2AndAnalyticJacobian) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 20; ++trial) {
    std::array<double, 3> a{u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng)};
    const Eigen::MatrixXd info = RandomInformation(3, &rng);
    const Pose3 Ta = PoseFromPlanar(a[0], a[1], a[2]), Tb = PoseFromPlanar(b[0], b[1], b[2]);
    std::unique_ptr<ceres::CostFunction> at_truth(
        NewSe2BetweenCost(PlanarFromPose(Ta.Inverse() * Tb), info));
    EXPECT_LT(Evaluate(*at_truth, {a.data(), b.data()}).norm(), 1e-9);

    const Eigen::Vector3d z(u(rng), u(rng), u(rng));
    std::unique_ptr<ceres::CostFunction> cost(NewSe2BetweenCost(z, info));
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> Ja, Jb;
    const Eigen::VectorXd r = Evaluate(*cost, {a.data(), b.data()}, {Ja.data(), Jb.data()});
    // g2o: delta = Z^-1 (Ta^-1 Tb), e = [t(delta); wrap(yaw(delta))].
    const Eigen::Vector3d e = PlanarFromPose(PoseFromPlanar(z[0], z[1], z[2]).Inverse() *
                                             (Ta.Inverse() * Tb));
    EXPECT_NEAR(r.squaredNorm(), e.dot(info * e), 1e-8 * (1 + e.dot(info * e)));
    EXPECT_LT((Ja - NumericJacobian(*cost, {a.data(), b.data()}, 0, 3)).norm(), 1e-5);
    EXPECT_LT((Jb - NumericJacobian(*cost, {a.data(), b.data()}, 1, 3)).norm(), 1e-5);
  }
}

TEST(PriorCosts, ZeroAtTruth) {
  std::mt19937 rng(5);
  const Pose3 T = RandomPose(&rng);
  auto block = Block(T);
  std::unique_ptr<ceres::CostFunction> se3(NewSe3PriorCost(T, RandomInformation(6, &rng)));
  EXPECT_LT(Evaluate(*se3, {block.data()}).norm(), 1e-12);
  auto off = Block(RandomPose(&rng));
  Eigen::Matrix<double, 6, 7, Eigen::RowMajor> J3;
  Evaluate(*se3, {off.data()}, {J3.data()});
  const Eigen::MatrixXd N3 = NumericTangentJacobian(*se3, {off.data()}, 0);
  EXPECT_LT((J3.leftCols<6>() - N3).norm(), 1e-5 * (1 + N3.norm()));
  std::array<double, 3> xyt{1.0, -2.0, 0.3};
  std::unique_ptr<ceres::CostFunction> se2(
      NewSe2PriorCost(Eigen::Vector3d(1.0, -2.0, 0.3), RandomInformation(3, &rng)));
  EXPECT_LT(Evaluate(*se2, {xyt.data()}).norm(), 1e-12);
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> J;
  Evaluate(*se2, {xyt.data()}, {J.data()});
  EXPECT_LT((J - NumericJacobian(*se2, {xyt.data()}, 0, 3)).norm(), 1e-5);
}

}  // namespace
}  // namespace tether::solver
