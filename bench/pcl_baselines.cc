#include "bench/pcl_baselines.h"

#include <chrono>

#include <pcl/features/normal_3d.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>
#include <pcl/registration/icp.h>

namespace tether::bench {
namespace {

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const std::vector<Eigen::Vector3d>& points) {
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->reserve(points.size());
  for (const auto& p : points) cloud->emplace_back(float(p.x()), float(p.y()), float(p.z()));
  return cloud;
}

pcl::PointCloud<pcl::PointXYZ>::Ptr Downsample(const pcl::PointCloud<pcl::PointXYZ>::Ptr& in,
                                               double voxel) {
  auto out = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(in);
  grid.setLeafSize(float(voxel), float(voxel), float(voxel));
  grid.filter(*out);
  return out;
}

pcl::PointCloud<pcl::PointNormal>::Ptr WithNormals(const pcl::PointCloud<pcl::PointXYZ>::Ptr& in) {
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
  auto normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  estimation.setInputCloud(in);
  estimation.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  estimation.setKSearch(20);
  estimation.compute(*normals);
  auto out = pcl::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  pcl::concatenateFields(*in, *normals, *out);
  return out;
}

// The same settings and call for every PCL registration class.
template <typename Registration, typename CloudPtr>
Eigen::Matrix4f Align(Registration* registration, const CloudPtr& source, const CloudPtr& target,
                      double max_correspondence_m, int max_iterations, bool* converged) {
  registration->setInputSource(source);
  registration->setInputTarget(target);
  registration->setMaxCorrespondenceDistance(max_correspondence_m);
  registration->setMaximumIterations(max_iterations);
  typename CloudPtr::element_type aligned;
  registration->align(aligned);
  *converged = registration->hasConverged();
  return registration->getFinalTransformation();
}

}  // namespace

PclRun RunPcl(const std::string& method, const std::vector<Eigen::Vector3d>& source_points,
              const std::vector<Eigen::Vector3d>& target_points, double voxel_m,
              double max_correspondence_m, int max_iterations) {
  const auto start = std::chrono::steady_clock::now();
  const auto source = Downsample(ToPcl(source_points), voxel_m);
  const auto target = Downsample(ToPcl(target_points), voxel_m);
  PclRun run;
  Eigen::Matrix4f T = Eigen::Matrix4f::Identity();
  if (method == "plane") {
    pcl::IterativeClosestPointWithNormals<pcl::PointNormal, pcl::PointNormal> icp;
    T = Align(&icp, WithNormals(source), WithNormals(target), max_correspondence_m,
              max_iterations, &run.converged);
  } else if (method == "gicp") {
    pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
    T = Align(&gicp, source, target, max_correspondence_m, max_iterations, &run.converged);
  } else {
    pcl::IterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> icp;
    T = Align(&icp, source, target, max_correspondence_m, max_iterations, &run.converged);
  }
  run.T_target_source = T.cast<double>();
  run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return run;
}

}  // namespace tether::bench
