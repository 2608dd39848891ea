#include "common/mapping/occupancy_grid.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unordered_set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace tether::mapping {
namespace {

constexpr double kOccupiedThreshold = 0.65, kFreeThreshold = 0.196;  // map_server's defaults

}  // namespace

absl::Status ValidateSensorModel(const InverseSensorModel& m) {
  if (!(0 < m.p_clamp_min && m.p_clamp_min < m.p_free && m.p_free < m.p_prior &&
        m.p_prior < m.p_occupied && m.p_occupied < m.p_clamp_max && m.p_clamp_max < 1)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "the sensor model needs 0 < clamp_min (%g) < p_free (%g) < prior (%g) < p_occ (%g) < clamp_max (%g) < 1",
        m.p_clamp_min, m.p_free, m.p_prior, m.p_occupied, m.p_clamp_max));
  }
  return absl::OkStatus();
}

double LogOdds(double p) { return std::log(p / (1 - p)); }
double Probability(double l) { return 1.0 / (1.0 + std::exp(-l)); }

OccupancyGrid2d::OccupancyGrid2d(double resolution_m, const InverseSensorModel& model)
    : resolution_(resolution_m),
      model_(model),
      l_free_(LogOdds(model.p_free)),
      l_occupied_(LogOdds(model.p_occupied)),
      l_prior_(LogOdds(model.p_prior)),
      l_min_(LogOdds(model.p_clamp_min)),
      l_max_(LogOdds(model.p_clamp_max)) {}

uint64_t OccupancyGrid2d::Key(const Eigen::Vector2i& c) {
  return (uint64_t(uint32_t(c.x())) << 32) | uint64_t(uint32_t(c.y()));
}
Eigen::Vector2i OccupancyGrid2d::Unkey(uint64_t key) {
  return {static_cast<int32_t>(uint32_t(key >> 32)), static_cast<int32_t>(uint32_t(key & 0xFFFFFFFFu))};
}

Eigen::Vector2i OccupancyGrid2d::CellOf(const Eigen::Vector2d& p) const {
  return {static_cast<int>(std::floor(p.x() / resolution_)), static_cast<int>(std::floor(p.y() / resolution_))};
}
Eigen::Vector2d OccupancyGrid2d::CellCentre(const Eigen::Vector2i& c) const {
  return (c.cast<double>() + Eigen::Vector2d::Constant(0.5)) * resolution_;
}

void OccupancyGrid2d::InsertScan(const Eigen::Vector2d& origin,
                                 const std::vector<Eigen::Vector2d>& endpoints,
                                 const std::vector<bool>& no_return) {
  std::unordered_set<uint64_t> free, occupied;
  const Eigen::Vector2i start = CellOf(origin);
  for (size_t i = 0; i < endpoints.size(); ++i) {
    if (!endpoints[i].allFinite()) continue;
    const Eigen::Vector2i end = CellOf(endpoints[i]);
    const bool hit = no_return.empty() || !no_return[i];
    // Bresenham from start to end, the end cell excluded.
    int x = start.x(), y = start.y();
    const int dx = std::abs(end.x() - x), dy = -std::abs(end.y() - y);
    const int sx = x < end.x() ? 1 : -1, sy = y < end.y() ? 1 : -1;
    int err = dx + dy;
    while (x != end.x() || y != end.y()) {
      free.insert(Key({x, y}));
      const int e2 = 2 * err;
      if (e2 >= dy) {
        err += dy;
        x += sx;
      }
      if (e2 <= dx) {
        err += dx;
        y += sy;
      }
    }
    if (hit) occupied.insert(Key(end));
    else free.insert(Key(end));
  }
  const auto update = [&](uint64_t key, double l_meas) {
    auto [it, inserted] = cells_.emplace(key, static_cast<float>(l_prior_));
    it->second = static_cast<float>(std::clamp(it->second + l_meas - l_prior_, l_min_, l_max_));
  };
  for (uint64_t key : occupied) update(key, l_occupied_);
  for (uint64_t key : free) {
    if (!occupied.count(key)) update(key, l_free_);
  }
}

void OccupancyGrid2d::InsertScan3d(const Eigen::Vector3d& origin,
                                   const std::vector<Eigen::Vector3d>& points_map, double z_min,
                                   double z_max) {
  std::vector<Eigen::Vector2d> endpoints;
  std::vector<bool> no_return;
  endpoints.reserve(points_map.size());
  no_return.reserve(points_map.size());
  for (const Eigen::Vector3d& p : points_map) {
    if (p.z() >= z_min && p.z() <= z_max) {
      endpoints.push_back(p.head<2>());
      no_return.push_back(false);
      continue;
    }
    // Where the ray leaves the slab (or the sensor itself when it starts outside).
    const double z = p.z() < z_min ? z_min : z_max;
    const double t = std::abs(p.z() - origin.z()) > 1e-12 ? (z - origin.z()) / (p.z() - origin.z()) : 0.0;
    endpoints.push_back((origin + std::clamp(t, 0.0, 1.0) * (p - origin)).head<2>());
    no_return.push_back(true);
  }
  InsertScan(origin.head<2>(), endpoints, no_return);
}

absl::Status OccupancyGrid2d::Fuse(const OccupancyGrid2d& other) {
  if (std::abs(other.resolution_ - resolution_) > 1e-12) {
    return absl::InvalidArgumentError("grids of different resolutions do not fuse");
  }
  for (const auto& [key, l] : other.cells_) {
    auto [it, inserted] = cells_.emplace(key, static_cast<float>(l_prior_));
    it->second = static_cast<float>(std::clamp(it->second + (l - other.l_prior_), l_min_, l_max_));
  }
  return absl::OkStatus();
}

double OccupancyGrid2d::LogOddsAt(const Eigen::Vector2i& c) const {
  const auto it = cells_.find(Key(c));
  return it == cells_.end() ? l_prior_ : it->second;
}

bool OccupancyGrid2d::Observed(const Eigen::Vector2i& c) const { return cells_.count(Key(c)) > 0; }

CellState OccupancyGrid2d::StateAt(const Eigen::Vector2i& c) const {
  const auto it = cells_.find(Key(c));
  if (it == cells_.end()) return CellState::kUnknown;
  const double p = Probability(it->second);
  return p > kOccupiedThreshold ? CellState::kOccupied : p < kFreeThreshold ? CellState::kFree : CellState::kUnknown;
}

bool OccupancyGrid2d::Bounds(Eigen::Vector2i* lo, Eigen::Vector2i* hi) const {
  if (cells_.empty()) return false;
  *lo = Eigen::Vector2i::Constant(std::numeric_limits<int>::max());
  *hi = Eigen::Vector2i::Constant(std::numeric_limits<int>::min());
  for (const auto& [key, l] : cells_) {
    const Eigen::Vector2i c = Unkey(key);
    *lo = lo->cwiseMin(c);
    *hi = hi->cwiseMax(c);
  }
  return true;
}

absl::Status OccupancyGrid2d::WriteMapServer(const std::string& path_stem) const {
  Eigen::Vector2i lo, hi;
  if (!Bounds(&lo, &hi)) return absl::FailedPreconditionError("the grid has no observed cell");
  const int width = hi.x() - lo.x() + 1, height = hi.y() - lo.y() + 1;
  std::string pgm = absl::StrCat("P5\n# tether occupancy grid, ", resolution_, " m/cell\n", width, " ", height, "\n255\n");
  const size_t header = pgm.size();
  pgm.resize(header + size_t(width) * height);
  for (int row = 0; row < height; ++row) {
    const int y = hi.y() - row;  // the image's top row is the largest y
    for (int x = lo.x(); x <= hi.x(); ++x) {
      const CellState s = StateAt({x, y});
      pgm[header + size_t(row) * width + (x - lo.x())] =
          static_cast<char>(s == CellState::kFree ? 254 : s == CellState::kOccupied ? 0 : 205);
    }
  }
  const std::string pgm_path = path_stem + ".pgm";
  {
    std::ofstream f(pgm_path, std::ios::binary | std::ios::trunc);
    f.write(pgm.data(), static_cast<std::streamsize>(pgm.size()));
    if (!f) return absl::PermissionDeniedError(absl::StrCat(pgm_path, ": write failed"));
  }
  const Eigen::Vector2d origin = lo.cast<double>() * resolution_;
  const std::string yaml = absl::StrFormat(
      "image: %s\nmode: trinary\nresolution: %.9g\norigin: [%.9g, %.9g, 0.0]\nnegate: 0\n"
      "occupied_thresh: %g\nfree_thresh: %g\n",
      std::filesystem::path(pgm_path).filename().string(), resolution_, origin.x(), origin.y(),
      kOccupiedThreshold, kFreeThreshold);
  std::ofstream f(path_stem + ".yaml", std::ios::trunc);
  f << yaml;
  if (!f) return absl::PermissionDeniedError(absl::StrCat(path_stem, ".yaml: write failed"));
  return absl::OkStatus();
}

absl::StatusOr<MapServerMap> ReadMapServer(const std::string& yaml_path) {
  std::ifstream yaml(yaml_path);
  if (!yaml) return absl::NotFoundError(absl::StrCat(yaml_path, ": cannot open"));
  MapServerMap map;
  std::string line, image;
  bool have_resolution = false, have_origin = false;
  while (std::getline(yaml, line)) {
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string key = line.substr(0, colon);
    std::string value = line.substr(colon + 1);
    value.erase(0, value.find_first_not_of(" \t"));
    if (key == "image") image = value;
    else if (key == "resolution") have_resolution = std::sscanf(value.c_str(), "%lf", &map.resolution) == 1;
    else if (key == "origin") have_origin = std::sscanf(value.c_str(), "[%lf, %lf", &map.origin.x(), &map.origin.y()) == 2;
  }
  if (image.empty() || !have_resolution || !have_origin || !(map.resolution > 0)) {
    return absl::InvalidArgumentError(absl::StrCat(yaml_path, ": needs image, resolution and origin"));
  }
  const std::filesystem::path pgm_path = std::filesystem::path(yaml_path).parent_path() / image;
  std::ifstream pgm(pgm_path, std::ios::binary);
  if (!pgm) return absl::NotFoundError(absl::StrCat(pgm_path.string(), ": cannot open"));
  std::string magic;
  pgm >> magic;
  const auto skip_comments = [&] {
    pgm >> std::ws;
    while (pgm.peek() == '#') {
      std::string comment;
      std::getline(pgm, comment);
      pgm >> std::ws;
    }
  };
  int max_value = 0;
  skip_comments();
  pgm >> map.width;
  skip_comments();
  pgm >> map.height;
  skip_comments();
  pgm >> max_value;
  pgm.get();
  if (magic != "P5" || !pgm || map.width <= 0 || map.height <= 0 || max_value != 255) {
    return absl::InvalidArgumentError(absl::StrCat(pgm_path.string(), ": not an 8-bit binary PGM"));
  }
  map.pixels.resize(size_t(map.width) * map.height);
  pgm.read(reinterpret_cast<char*>(map.pixels.data()), static_cast<std::streamsize>(map.pixels.size()));
  if (!pgm) return absl::InvalidArgumentError(absl::StrCat(pgm_path.string(), ": truncated"));
  return map;
}

}  // namespace tether::mapping
