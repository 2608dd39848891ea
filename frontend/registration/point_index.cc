#include "frontend/registration/point_index.h"

#include <nanoflann.hpp>

namespace tether::registration {
namespace {

struct Adaptor {
  const std::vector<Eigen::Vector3d>& points;
  size_t kdtree_get_point_count() const { return points.size(); }
  double kdtree_get_pt(size_t i, size_t dim) const { return points[i][dim]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Adaptor>,
                                                 Adaptor, 3, size_t>;

}  // namespace

struct PointIndex::Impl {
  explicit Impl(const std::vector<Eigen::Vector3d>& p)
      : points(p), adaptor{points}, tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10)) {
    tree.buildIndex();
  }
  std::vector<Eigen::Vector3d> points;
  Adaptor adaptor;
  Tree tree;
};

PointIndex::PointIndex(const std::vector<Eigen::Vector3d>& points)
    : impl_(std::make_unique<Impl>(points)) {}
PointIndex::~PointIndex() = default;

bool PointIndex::Nearest(const Eigen::Vector3d& query, size_t* index,
                         double* squared_distance) const {
  if (impl_->points.empty()) return false;
  return impl_->tree.knnSearch(query.data(), 1, index, squared_distance) == 1;
}

void PointIndex::KNearest(const Eigen::Vector3d& query, size_t k, std::vector<size_t>* indices,
                          std::vector<double>* squared_distances) const {
  indices->resize(k);
  squared_distances->resize(k);
  const size_t found =
      impl_->tree.knnSearch(query.data(), k, indices->data(), squared_distances->data());
  indices->resize(found);
  squared_distances->resize(found);
}

}  // namespace tether::registration
