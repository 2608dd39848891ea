#include "frontend/registration/registration.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <functional>
#include <thread>
#include <unordered_map>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "frontend/registration/point_index.h"

namespace tether::registration {
namespace {

// Runs body(begin, end, worker) over [0, n) split into `threads` contiguous chunks.
void ParallelFor(size_t n, int threads, const std::function<void(size_t, size_t, int)>& body) {
  const int workers = std::max(1, std::min<int>(threads, static_cast<int>(n / 256) + 1));
  std::vector<std::thread> pool;
  const size_t chunk = (n + workers - 1) / workers;
  for (int w = 1; w < workers; ++w) {
    pool.emplace_back(body, std::min(n, w * chunk), std::min(n, (w + 1) * chunk), w);
  }
  body(0, std::min(n, chunk), 0);
  for (auto& t : pool) t.join();
}

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

// Geman-McClure weight for a residual of length r: (k^2 / (k^2 + r^2))^2 (its IRLS weight).
double RobustWeight(double r, double k) {
  const double k2 = k * k;
  const double a = k2 / (k2 + r * r);
  return a * a;
}

struct Accumulator {
  Matrix6d H = Matrix6d::Zero();
  Vector6d b = Vector6d::Zero();
  double weighted_chi2 = 0.0;  // sum w r^2 (r^2 = e^T M e for GICP)
  double weight_sum = 0.0;
  double sum_sq_distance = 0.0;
  size_t correspondences = 0;
  size_t inliers = 0;
  int residual_dims = 0;
};

}  // namespace

std::vector<Eigen::Vector3d> VoxelDownsample(const std::vector<Eigen::Vector3d>& points,
                                             double voxel_m) {
  if (voxel_m <= 0.0) return points;
  struct Cell {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int count = 0;
  };
  std::unordered_map<uint64_t, size_t> index;
  std::vector<Cell> cells;
  index.reserve(points.size());
  for (const Eigen::Vector3d& p : points) {
    if (!p.allFinite()) continue;
    const Eigen::Vector3d c = (p / voxel_m).array().floor();
    // 21 bits per axis, offset to keep them positive: +-1M voxels.
    const uint64_t key = (static_cast<uint64_t>(static_cast<int64_t>(c.x()) + (1 << 20)) << 42) |
                         (static_cast<uint64_t>(static_cast<int64_t>(c.y()) + (1 << 20)) << 21) |
                         static_cast<uint64_t>(static_cast<int64_t>(c.z()) + (1 << 20));
    auto [it, inserted] = index.emplace(key, cells.size());
    if (inserted) cells.emplace_back();
    cells[it->second].sum += p;
    ++cells[it->second].count;
  }
  std::vector<Eigen::Vector3d> out;
  out.reserve(cells.size());
  for (const Cell& c : cells) out.push_back(c.sum / c.count);
  return out;
}

PreparedCloud::PreparedCloud(std::vector<Eigen::Vector3d> points, int covariance_neighbors,
                             int num_threads, bool planar)
    : points_(std::move(points)), index_(std::make_unique<PointIndex>(points_)) {
  covariances_.resize(points_.size());
  normals_.resize(points_.size());
  const size_t k = static_cast<size_t>(std::max(3, covariance_neighbors));
  ParallelFor(points_.size(), num_threads, [&](size_t begin, size_t end, int) {
    std::vector<size_t> idx;
    std::vector<double> d2;
    for (size_t i = begin; i < end; ++i) {
      index_->KNearest(points_[i], k, &idx, &d2);
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (size_t j : idx) mean += points_[j];
      mean /= static_cast<double>(idx.size());
      Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
      for (size_t j : idx) C += (points_[j] - mean) * (points_[j] - mean).transpose();
      C /= static_cast<double>(idx.size());
      if (planar) {
        // Line fit in the plane: the normal is the xy eigenvector of the smaller eigenvalue.
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig2(C.topLeftCorner<2, 2>());
        normals_[i] = Eigen::Vector3d(eig2.eigenvectors()(0, 0), eig2.eigenvectors()(1, 0), 0.0);
        covariances_[i] = Eigen::Matrix3d::Identity();
        continue;
      }
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
      eig.computeDirect(C);
      normals_[i] = eig.eigenvectors().col(0);  // smallest eigenvalue: the surface normal
      // Plane model: unit variance in the plane, 1e-3 along the normal (Segal et al. 2009).
      const Eigen::Vector3d values(1e-3, 1.0, 1.0);
      covariances_[i] = eig.eigenvectors() * values.asDiagonal() * eig.eigenvectors().transpose();
    }
  });
}

PreparedCloud::~PreparedCloud() = default;

RegistrationResult Align(const PreparedCloud& source, const PreparedCloud& target,
                         const Pose3& guess, const RegistrationConfig& config) {
  const auto start = std::chrono::steady_clock::now();
  RegistrationResult result;
  Pose3 T = guess;
  const double max_d2 = config.max_correspondence_m * config.max_correspondence_m;
  const int workers = std::max(1, config.num_threads);
  // Planar clouds have in-plane normals and no GICP covariances: point-to-line.
  const Method method = config.planar ? Method::kPointToPlane : config.method;
  Accumulator total;
  const auto linearise = [&](const Pose3& pose) {
    std::vector<Accumulator> parts(workers);
    const Eigen::Matrix3d R = pose.rotation.toRotationMatrix();
    ParallelFor(source.points().size(), workers, [&](size_t begin, size_t end, int w) {
      Accumulator& acc = parts[w];
      for (size_t i = begin; i < end; ++i) {
        const Eigen::Vector3d& p = source.points()[i];
        const Eigen::Vector3d moved = R * p + pose.translation;
        size_t j;
        double d2;
        if (!target.index().Nearest(moved, &j, &d2) || d2 > max_d2) continue;
        ++acc.correspondences;
        acc.sum_sq_distance += d2;
        const Eigen::Vector3d e = moved - target.points()[j];
        // d(T Exp(delta) p) / d delta = R [I, -[p]x]
        Eigen::Matrix<double, 3, 6> J;
        J.leftCols<3>() = R;
        J.rightCols<3>() = -R * Skew(p);
        const double w_robust = RobustWeight(std::sqrt(d2), config.robust_kernel_m);
        if (w_robust > 0.25) ++acc.inliers;
        switch (method) {
          case Method::kPointToPoint: {
            acc.H += w_robust * J.transpose() * J;
            acc.b += w_robust * J.transpose() * e;
            acc.weighted_chi2 += w_robust * e.squaredNorm();
            acc.residual_dims += 3;
            break;
          }
          case Method::kPointToPlane: {
            const Eigen::Vector3d& n = target.normals()[j];
            const double r = n.dot(e);
            const Eigen::Matrix<double, 1, 6> Jr = n.transpose() * J;
            const double w = RobustWeight(r, config.robust_kernel_m);
            acc.H += w * Jr.transpose() * Jr;
            acc.b += w * Jr.transpose() * r;
            acc.weighted_chi2 += w * r * r;
            acc.residual_dims += 1;
            break;
          }
          case Method::kGicp: {
            const Eigen::Matrix3d C = target.covariances()[j] + R * source.covariances()[i] * R.transpose();
            const Eigen::Matrix3d M = C.inverse();
            acc.H += w_robust * J.transpose() * M * J;
            acc.b += w_robust * J.transpose() * M * e;
            acc.weighted_chi2 += w_robust * e.dot(M * e);
            acc.residual_dims += 3;
            break;
          }
        }
        acc.weight_sum += w_robust;
      }
    });
    Accumulator sum;
    for (const Accumulator& a : parts) {
      sum.H += a.H;
      sum.b += a.b;
      sum.weighted_chi2 += a.weighted_chi2;
      sum.weight_sum += a.weight_sum;
      sum.sum_sq_distance += a.sum_sq_distance;
      sum.correspondences += a.correspondences;
      sum.inliers += a.inliers;
      sum.residual_dims += a.residual_dims;
    }
    return sum;
  };

  // Planar: solve for x, y and yaw only.
  const std::array<int, 3> kPlanar = {0, 1, 5};
  const auto solve = [&](const Accumulator& a) -> Vector6d {
    if (!config.planar) return -a.H.ldlt().solve(a.b);
    Eigen::Matrix3d H3;
    Eigen::Vector3d b3;
    for (int r = 0; r < 3; ++r) {
      b3[r] = a.b[kPlanar[r]];
      for (int c = 0; c < 3; ++c) H3(r, c) = a.H(kPlanar[r], kPlanar[c]);
    }
    const Eigen::Vector3d d3 = -H3.ldlt().solve(b3);
    Vector6d d = Vector6d::Zero();
    for (int r = 0; r < 3; ++r) d[kPlanar[r]] = d3[r];
    return d;
  };
  for (int iteration = 0; iteration < config.max_iterations; ++iteration) {
    total = linearise(T);
    result.iterations = iteration + 1;
    if (total.correspondences < 6) break;
    const Vector6d delta = solve(total);
    if (!delta.allFinite()) break;
    const Eigen::Vector3d w = delta.tail<3>();
    const double angle = w.norm();
    const Eigen::Quaterniond dq =
        angle < 1e-12 ? Eigen::Quaterniond::Identity()
                      : Eigen::Quaterniond(Eigen::AngleAxisd(angle, w / angle));
    T = T * Pose3{dq, delta.head<3>()};
    if (delta.head<3>().norm() < config.translation_tolerance_m &&
        angle < config.rotation_tolerance_rad) {
      result.converged = true;
      break;
    }
  }
  total = linearise(T);  // statistics at the final estimate
  const size_t n = source.points().size();
  result.T_target_source = T;
  result.num_inliers = total.inliers;
  result.overlap = n ? static_cast<double>(total.correspondences) / n : 0.0;
  result.inlier_ratio = n ? static_cast<double>(total.inliers) / n : 0.0;
  result.rmse_m = total.correspondences ? std::sqrt(total.sum_sq_distance / total.correspondences) : 0.0;
  if (config.planar) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(total.H.topLeftCorner<2, 2>());
    const Eigen::Vector2d values = eig.eigenvalues();
    result.alignability = values[1] > 0 ? std::max(0.0, values[0]) / values[1] : 0.0;
    result.degenerate_direction = Eigen::Vector3d(eig.eigenvectors()(0, 0), eig.eigenvectors()(1, 0), 0.0);
  } else {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(total.H.topLeftCorner<3, 3>());
    const Eigen::Vector3d values = eig.eigenvalues();  // ascending
    result.alignability = values[2] > 0 ? std::max(0.0, values[0]) / values[2] : 0.0;
    result.degenerate_direction = eig.eigenvectors().col(0);
  }
  result.degenerate = result.alignability < config.degenerate_ratio;
  // Residual variance per residual dimension, the weights' effective count taken as is.
  const double dof = std::max(1.0, static_cast<double>(total.residual_dims) - 6.0);
  const double variance = std::max(total.weighted_chi2 / dof, 1e-12);
  result.information = total.H / variance;
  result.information = 0.5 * (result.information + result.information.transpose());
  if (config.information_correlation_m > 0 && n > 0) {
    // Residuals of nearby points are not independent (the same surface, the same systematic
    // deviation): count one measurement per cell of the correlation length, so that the
    // information is that of the cloud's N_eff independent cells rather than of its N points.
    const double effective =
        static_cast<double>(VoxelDownsample(source.points(), config.information_correlation_m).size());
    result.information *= std::min(1.0, effective / static_cast<double>(n));
  }
  if (config.planar) {
    Matrix6d planar_information = Matrix6d::Zero();
    for (int r : kPlanar)
      for (int c : kPlanar) planar_information(r, c) = result.information(r, c);
    result.information = planar_information;
  }
  result.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

Eigen::Matrix3d PlanarInformation(const RegistrationResult& result) {
  const int index[3] = {0, 1, 5};
  Eigen::Matrix3d info;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) info(r, c) = result.information(index[r], index[c]);
  return info;
}

}  // namespace tether::registration
