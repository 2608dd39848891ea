#include "frontend/registration/registration.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <functional>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "frontend/registration/point_index.h"
#include "frontend/registration/voxel_hash.h"
#include "frontend/registration/worker_pool.h"

namespace tether::registration {
namespace {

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
                                             double voxel_m, int num_threads) {
  if (voxel_m <= 0.0) return points;
  struct Cell {
    uint64_t key;
    Eigen::Vector3d sum;
    int count;
  };
  const double inverse = 1.0 / voxel_m;
  // Each chunk of the points gets its own cells; the chunks' cells are merged in chunk order,
  // which keeps the order of first appearance.
  const int chunks = std::max(1, std::min<int>(num_threads, static_cast<int>(points.size() / 16384) + 1));
  std::vector<std::vector<Cell>> chunk_cells(chunks);
  ParallelFor(points.size(), chunks, [&](size_t begin, size_t end, int chunk) {
    VoxelHashIndex index((end - begin) / 4);
    std::vector<Cell>& cells = chunk_cells[chunk];
    for (size_t i = begin; i < end; ++i) {
      const Eigen::Vector3d& p = points[i];
      if (!p.allFinite()) continue;
      const uint64_t key = VoxelKey(VoxelOf(p, inverse));
      bool inserted;
      const int32_t k = index.FindOrInsert(key, static_cast<int32_t>(cells.size()), &inserted);
      if (inserted) cells.push_back({key, Eigen::Vector3d::Zero(), 0});
      cells[k].sum += p;
      ++cells[k].count;
    }
  });
  std::vector<Cell>& cells = chunk_cells[0];
  if (chunks > 1) {
    VoxelHashIndex index(2 * cells.size());
    bool inserted;
    for (size_t k = 0; k < cells.size(); ++k) index.FindOrInsert(cells[k].key, static_cast<int32_t>(k), &inserted);
    for (int chunk = 1; chunk < chunks; ++chunk) {
      for (const Cell& c : chunk_cells[chunk]) {
        const int32_t k = index.FindOrInsert(c.key, static_cast<int32_t>(cells.size()), &inserted);
        if (inserted) {
          cells.push_back(c);
        } else {
          cells[k].sum += c.sum;
          cells[k].count += c.count;
        }
      }
    }
  }
  std::vector<Eigen::Vector3d> out;
  out.reserve(cells.size());
  for (const Cell& c : cells) out.push_back(c.sum / c.count);
  return out;
}

namespace {

// Plane model (Segal et al. 2009): the scatter's eigenvectors with unit variance in the plane
// and 1e-3 along the normal (the eigenvector of the smallest eigenvalue, written to *normal).
Eigen::Matrix3d PlaneRegularised(const Eigen::Matrix3d& scatter, Eigen::Vector3d* normal) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
  eig.computeDirect(scatter);
  if (normal) *normal = eig.eigenvectors().col(0);
  const Eigen::Vector3d values(1e-3, 1.0, 1.0);
  return eig.eigenvectors() * values.asDiagonal() * eig.eigenvectors().transpose();
}

}  // namespace

PreparedCloud::PreparedCloud(std::vector<Eigen::Vector3d> points, int covariance_neighbors,
                             int num_threads, bool planar, const Eigen::Vector3d& viewpoint)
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
      covariances_[i] = PlaneRegularised(C, &normals_[i]);
      if (normals_[i].dot(viewpoint - points_[i]) < 0) normals_[i] = -normals_[i];
    }
  });
}

VoxelizedCloud::VoxelizedCloud(std::vector<Eigen::Vector3d> points, double cell_m, double resolution_m,
                               int num_threads)
    : points_(std::move(points)), inverse_resolution_(1.0 / resolution_m) {
  // Moments of the points per covariance cell: count, sum, and the sum of outer products.
  struct Moments {
    double count = 0;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
  };
  const double inverse_cell = 1.0 / cell_m;
  VoxelHashIndex cell_index(points_.size());
  std::vector<Moments> cells;
  std::vector<VoxelCoord> cell_coords;
  cell_of_point_.resize(points_.size());
  for (size_t i = 0; i < points_.size(); ++i) {
    const Eigen::Vector3d& p = points_[i];
    const VoxelCoord c = VoxelOf(p, inverse_cell);
    bool inserted;
    const int32_t k = cell_index.FindOrInsert(VoxelKey(c), static_cast<int32_t>(cells.size()), &inserted);
    if (inserted) {
      cells.emplace_back();
      cell_coords.push_back(c);
    }
    cells[k].count += 1;
    cells[k].sum += p;
    cells[k].outer += p * p.transpose();
    cell_of_point_[i] = k;
  }
  // One covariance per cell, from the 3x3x3 block of cells around it: a neighbourhood of
  // radius 1 to 1.7 cells, the scatter S / n - mean mean^T, plane-regularised. Fewer than
  // three points span no plane: those keep the isotropic unit covariance (point-to-point).
  cell_covariances_.resize(cells.size());
  ParallelFor(cells.size(), num_threads, [&](size_t begin, size_t end, int) {
    for (size_t k = begin; k < end; ++k) {
      Moments block;
      const VoxelCoord& c = cell_coords[k];
      for (int64_t dx = -1; dx <= 1; ++dx)
        for (int64_t dy = -1; dy <= 1; ++dy)
          for (int64_t dz = -1; dz <= 1; ++dz) {
            const int32_t j = cell_index.Find(VoxelKey({c.x + dx, c.y + dy, c.z + dz}));
            if (j < 0) continue;
            block.count += cells[j].count;
            block.sum += cells[j].sum;
            block.outer += cells[j].outer;
          }
      if (block.count < 3) {
        cell_covariances_[k] = Eigen::Matrix3d::Identity();
        continue;
      }
      const Eigen::Vector3d mean = block.sum / block.count;
      cell_covariances_[k] = PlaneRegularised(block.outer / block.count - mean * mean.transpose(), nullptr);
    }
  });

  // The Gaussian voxel map: mean of the points and mean of their covariances per voxel.
  voxel_index_ = std::make_unique<VoxelHashIndex>(points_.size() / 8);
  for (size_t i = 0; i < points_.size(); ++i) {
    bool inserted;
    const int32_t k = voxel_index_->FindOrInsert(VoxelKey(VoxelOf(points_[i], inverse_resolution_)),
                                                 static_cast<int32_t>(voxels_.size()), &inserted);
    if (inserted) voxels_.push_back({Eigen::Vector3d::Zero(), Eigen::Matrix3d::Zero(), 0});
    voxels_[k].mean += points_[i];
    voxels_[k].covariance += covariance(i);
    ++voxels_[k].count;
  }
  for (Voxel& v : voxels_) {
    v.mean /= v.count;
    v.covariance /= v.count;
  }
}

VoxelizedCloud::~VoxelizedCloud() = default;

int32_t VoxelizedCloud::FindIndex(const Eigen::Vector3d& p, const Eigen::Vector3i& offset) const {
  VoxelCoord c = VoxelOf(p, inverse_resolution_);
  c.x += offset.x();
  c.y += offset.y();
  c.z += offset.z();
  return voxel_index_->Find(VoxelKey(c));
}

PreparedCloud::~PreparedCloud() = default;

namespace {

Accumulator Sum(const std::vector<Accumulator>& parts) {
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
}

// d(T Exp(delta) p) / d delta = R [I, -[p]x]
Eigen::Matrix<double, 3, 6> PointJacobian(const Eigen::Matrix3d& R, const Eigen::Vector3d& p) {
  Eigen::Matrix<double, 3, 6> J;
  J.leftCols<3>() = R;
  J.rightCols<3>() = -R * Skew(p);
  return J;
}

// Normal equations of every source point against its nearest target point.
Accumulator LinearisePoints(const PreparedCloud& source, const PreparedCloud& target, const Pose3& pose,
                            Method method, const RegistrationConfig& config) {
  const int workers = std::max(1, config.num_threads);
  const double max_d2 = config.max_correspondence_m * config.max_correspondence_m;
  std::vector<Accumulator> parts(workers);
  const Eigen::Matrix3d R = pose.rotation.toRotationMatrix();
  const bool same_side_only = config.same_side_pairs_only && !config.planar;
  ParallelFor(source.points().size(), workers, [&](size_t begin, size_t end, int worker) {
    Accumulator acc;  // local: neighbouring parts[] share cache lines
    for (size_t i = begin; i < end; ++i) {
      const Eigen::Vector3d& p = source.points()[i];
      const Eigen::Vector3d moved = R * p + pose.translation;
      size_t j;
      double d2;
      if (!target.index().Nearest(moved, &j, &d2) || d2 > max_d2) continue;
      // The two faces of a wall (normals facing each viewpoint) are not one surface.
      if (same_side_only && (R * source.normals()[i]).dot(target.normals()[j]) < 0) continue;
      ++acc.correspondences;
      acc.sum_sq_distance += d2;
      const Eigen::Vector3d e = moved - target.points()[j];
      const Eigen::Matrix<double, 3, 6> J = PointJacobian(R, p);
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
        case Method::kGicp:
        case Method::kVgicp: {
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
    parts[worker] = acc;
  });
  return Sum(parts);
}

// VGICP's normal equations: each source point against the target voxels it is paired with,
// with the distribution-to-distribution covariance C_voxel + R C_point R^T, weighted by the
// square root of the voxel's count. Worked in the source frame, where the Jacobian's structure
// leaves little to multiply: with e' = R^T e = p - R^T (mu - t), A = (R^T C_voxel R + C_point)^-1
// = R^T M R and S = [p]x, J^T M J = [[A, -A S], [S A, -S A S]] and J^T M e = [A e'; p x A e'].
Accumulator LineariseVoxels(const VoxelizedCloud& source, const VoxelizedCloud& target, const Pose3& pose,
                            const RegistrationConfig& config) {
  const int workers = std::max(1, config.num_threads);
  static const Eigen::Vector3i kOffsets[7] = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0},
                                              {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const int neighbours = config.vgicp_neighbours >= 7 ? 7 : 1;
  const Eigen::Matrix3d R = pose.rotation.toRotationMatrix();
  // The target voxels in the source frame, once per linearisation.
  const std::vector<VoxelizedCloud::Voxel>& voxels = target.voxels();
  std::vector<Eigen::Vector3d> mean_in_source(voxels.size());
  std::vector<Eigen::Matrix3d> covariance_in_source(voxels.size());
  ParallelFor(voxels.size(), workers, [&](size_t begin, size_t end, int) {
    for (size_t k = begin; k < end; ++k) {
      mean_in_source[k] = R.transpose() * (voxels[k].mean - pose.translation);
      covariance_in_source[k] = R.transpose() * voxels[k].covariance * R;
    }
  });
  std::vector<Accumulator> parts(workers);
  ParallelFor(source.points().size(), workers, [&](size_t begin, size_t end, int worker) {
    Accumulator acc;  // local: neighbouring parts[] share cache lines
    for (size_t i = begin; i < end; ++i) {
      const Eigen::Vector3d& p = source.points()[i];
      const Eigen::Vector3d moved = R * p + pose.translation;
      const Eigen::Matrix3d& point_covariance = source.covariance(i);
      const Eigen::Matrix3d S = Skew(p);
      bool paired = false;
      for (int k = 0; k < neighbours; ++k) {
        const int32_t v = target.FindIndex(moved, kOffsets[k]);
        if (v < 0) continue;
        const Eigen::Vector3d e = p - mean_in_source[v];
        if (!paired) {
          ++acc.correspondences;
          ++acc.inliers;
          acc.sum_sq_distance += e.squaredNorm();
          paired = true;
        }
        const Eigen::Matrix3d A = (covariance_in_source[v] + point_covariance).inverse();
        const double weight = std::sqrt(static_cast<double>(voxels[v].count));
        const Eigen::Matrix3d AS = A * S;
        const Eigen::Vector3d g = A * e;
        acc.H.topLeftCorner<3, 3>() += weight * A;
        acc.H.topRightCorner<3, 3>() -= weight * AS;
        acc.H.bottomRightCorner<3, 3>() -= weight * (S * AS);
        acc.b.head<3>() += weight * g;
        acc.b.tail<3>() += weight * p.cross(g);
        acc.weighted_chi2 += weight * e.dot(g);
        acc.residual_dims += 3;
        acc.weight_sum += weight;
      }
    }
    parts[worker] = acc;
  });
  Accumulator sum = Sum(parts);
  sum.H.bottomLeftCorner<3, 3>() = sum.H.topRightCorner<3, 3>().transpose();
  return sum;
}

// Gauss-Newton from `guess` on the normal equations `linearise` gives, then the result's
// statistics, alignability and information at the final estimate.
RegistrationResult Iterate(const std::function<Accumulator(const Pose3&)>& linearise,
                           const std::vector<Eigen::Vector3d>& source_points, const Pose3& guess,
                           const RegistrationConfig& config) {
  const auto start = std::chrono::steady_clock::now();
  RegistrationResult result;
  Pose3 T = guess;
  Accumulator total;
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
  const size_t n = source_points.size();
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
        static_cast<double>(VoxelDownsample(source_points, config.information_correlation_m).size());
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

}  // namespace

RegistrationResult Align(const PreparedCloud& source, const PreparedCloud& target,
                         const Pose3& guess, const RegistrationConfig& config) {
  // Planar clouds have in-plane normals and no GICP covariances: point-to-line.
  const Method method = config.planar ? Method::kPointToPlane : config.method;
  return Iterate([&](const Pose3& pose) { return LinearisePoints(source, target, pose, method, config); },
                 source.points(), guess, config);
}

RegistrationResult Align(const VoxelizedCloud& source, const VoxelizedCloud& target,
                         const Pose3& guess, const RegistrationConfig& config) {
  RegistrationConfig voxel_config = config;
  voxel_config.planar = false;
  return Iterate([&](const Pose3& pose) { return LineariseVoxels(source, target, pose, voxel_config); },
                 source.points(), guess, voxel_config);
}

Pose3 GuessAlongDirection(const Pose3& T_target_source, const Eigen::Vector3d& direction_source,
                          const Pose3& guess) {
  const Eigen::Vector3d d = T_target_source.rotation * direction_source;  // in the target's frame
  Pose3 out = T_target_source;
  out.translation += d * d.dot(guess.translation - T_target_source.translation);
  return out;
}

Matrix6d InformationWithPriorAlong(const Matrix6d& information, const Eigen::Vector3d& direction_source,
                                   double sigma_m) {
  Vector6d u = Vector6d::Zero();
  u.head<3>() = direction_source.normalized();
  const Matrix6d Q = Matrix6d::Identity() - u * u.transpose();
  return Q * information * Q + u * u.transpose() / (sigma_m * sigma_m);
}

double SurfaceAgreement(const PreparedCloud& source, const PreparedCloud& target,
                        const Pose3& T_target_source, double tolerance_m, double max_distance_m) {
  if (source.points().empty() || target.points().empty()) return 0.0;
  const double max_d2 = max_distance_m * max_distance_m;
  size_t on_surface = 0;
  for (const Eigen::Vector3d& p : source.points()) {
    const Eigen::Vector3d moved = T_target_source * p;
    size_t nearest = 0;
    double d2 = 0.0;
    if (!target.index().Nearest(moved, &nearest, &d2) || d2 > max_d2) continue;
    const double off_plane = target.normals()[nearest].dot(moved - target.points()[nearest]);
    on_surface += std::abs(off_plane) <= tolerance_m ? 1 : 0;
  }
  return static_cast<double>(on_surface) / static_cast<double>(source.points().size());
}

Eigen::Matrix3d PlanarInformation(const RegistrationResult& result) {
  const int index[3] = {0, 1, 5};
  Eigen::Matrix3d info;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) info(r, c) = result.information(index[r], index[c]);
  return info;
}

}  // namespace tether::registration
