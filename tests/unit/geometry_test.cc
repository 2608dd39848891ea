#include "common/geometry.h"

#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace tether {
namespace {

TEST(Geometry, ComposeWithInverseIsIdentity) {
  const Pose3 T{Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized())),
                Eigen::Vector3d(1.0, -2.0, 0.5)};
  EXPECT_POSE_NEAR(T * T.Inverse(), Pose3::Identity(), 1e-12, 1e-9);
  const Eigen::Vector3d p(0.3, 0.2, -1.0);
  EXPECT_NEAR((T.Inverse() * (T * p) - p).norm(), 0.0, 1e-12);
}

TEST(Geometry, PlanarRoundTrip) {
  for (double yaw : {-3.1, -1.0, 0.0, 0.5, 3.1}) {
    const Eigen::Vector3d xyt = PlanarFromPose(PoseFromPlanar(1.5, -2.5, yaw));
    EXPECT_NEAR(xyt[0], 1.5, 1e-12);
    EXPECT_NEAR(xyt[1], -2.5, 1e-12);
    EXPECT_NEAR(xyt[2], yaw, 1e-12);
  }
}

TEST(Geometry, WrapAngleStaysInHalfOpenInterval) {
  EXPECT_NEAR(WrapAngle(3 * M_PI / 2), -M_PI / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(-3 * M_PI / 2), M_PI / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(-M_PI), M_PI, 1e-12);
  EXPECT_NEAR(WrapAngle(0.25), 0.25, 1e-15);
}

TEST(Geometry, G2oErrorPicksPositiveScalarPart) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()));
  const Pose3 a{q, Eigen::Vector3d(1, 2, 3)};
  const Pose3 b{Eigen::Quaterniond(-q.w(), -q.x(), -q.y(), -q.z()), Eigen::Vector3d(1, 2, 3)};
  EXPECT_TRUE(G2oSe3Error(a).isApprox(G2oSe3Error(b)));
  EXPECT_NEAR(G2oSe3Error(a)[3], std::sin(0.1), 1e-12);
}

}  // namespace
}  // namespace tether
