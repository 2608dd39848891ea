#include "common/graph/information.h"

#include <algorithm>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace tether::graph {

double MinEigenvalue(const Eigen::MatrixXd& information) {
  const Eigen::MatrixXd sym = 0.5 * (information + information.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(sym, Eigen::EigenvaluesOnly);
  return solver.eigenvalues().minCoeff();
}

Eigen::MatrixXd NearestPositiveDefinite(const Eigen::MatrixXd& information,
                                        double relative_floor) {
  const Eigen::MatrixXd sym = 0.5 * (information + information.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(sym);
  Eigen::VectorXd values = solver.eigenvalues();
  const double floor = relative_floor * values.cwiseAbs().maxCoeff();
  for (int i = 0; i < values.size(); ++i) values[i] = std::max(values[i], floor);
  Eigen::MatrixXd repaired =
      solver.eigenvectors() * values.asDiagonal() * solver.eigenvectors().transpose();
  return 0.5 * (repaired + repaired.transpose());
}

void SubstituteIsotropicInformation(PoseGraph* graph) {
  for (Edge& edge : graph->edges) {
    if (edge.planar) {
      const Eigen::Matrix2d sigma_t = edge.information.topLeftCorner<2, 2>().inverse();
      const double tau = 2.0 / sigma_t.trace();
      const double kappa = edge.information(2, 2);
      Eigen::MatrixXd iso = Eigen::MatrixXd::Zero(3, 3);
      iso.diagonal() << tau, tau, 2.0 * kappa;
      edge.information = iso;
    } else {
      const Eigen::Matrix3d sigma_t = edge.information.topLeftCorner<3, 3>().inverse();
      const Eigen::Matrix3d sigma_r = edge.information.bottomRightCorner<3, 3>().inverse();
      const double tau = 3.0 / sigma_t.trace();
      const double kappa = 3.0 / (2.0 * sigma_r.trace());
      Eigen::MatrixXd iso = Eigen::MatrixXd::Zero(6, 6);
      iso.diagonal() << tau, tau, tau, 8.0 * kappa, 8.0 * kappa, 8.0 * kappa;
      edge.information = iso;
    }
  }
}

}  // namespace tether::graph
