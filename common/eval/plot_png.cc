#include "common/eval/plot_png.h"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "absl/strings/str_cat.h"

namespace tether::eval {
namespace {

class Canvas {
 public:
  Canvas(int width, int height) : width_(width), height_(height), rgb_(3 * width * height, 255) {}

  void Dot(int x, int y, uint8_t r, uint8_t g, uint8_t b, int thickness) {
    const int lo = -(thickness - 1) / 2, hi = thickness / 2;
    for (int dy = lo; dy <= hi; ++dy) {
      for (int dx = lo; dx <= hi; ++dx) {
        const int px = x + dx, py = y + dy;
        if (px < 0 || py < 0 || px >= width_ || py >= height_) continue;
        uint8_t* p = &rgb_[3 * (py * width_ + px)];
        p[0] = r;
        p[1] = g;
        p[2] = b;
      }
    }
  }

  // Bresenham's line algorithm.
  void Line(int x0, int y0, int x1, int y1, uint8_t r, uint8_t g, uint8_t b, int thickness) {
    const int dx = std::abs(x1 - x0), dy = -std::abs(y1 - y0);
    const int sx = x0 < x1 ? 1 : -1, sy = y0 < y1 ? 1 : -1;
    int err = dx + dy;
    for (;;) {
      Dot(x0, y0, r, g, b, thickness);
      if (x0 == x1 && y0 == y1) break;
      const int e2 = 2 * err;
      if (e2 >= dy) {
        err += dy;
        x0 += sx;
      }
      if (e2 <= dx) {
        err += dx;
        y0 += sy;
      }
    }
  }

  absl::Status Save(const std::string& path) const {
    FILE* file = std::fopen(path.c_str(), "wb");
    if (!file) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot open for writing"));
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
    png_infop info = png ? png_create_info_struct(png) : nullptr;
    if (!png || !info || setjmp(png_jmpbuf(png))) {
      png_destroy_write_struct(&png, &info);
      std::fclose(file);
      return absl::InternalError(absl::StrCat(path, ": PNG encoding failed"));
    }
    png_init_io(png, file);
    png_set_IHDR(png, info, width_, height_, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (int y = 0; y < height_; ++y) {
      png_write_row(png, const_cast<png_bytep>(&rgb_[3 * y * width_]));
    }
    png_write_end(png, nullptr);
    png_destroy_write_struct(&png, &info);
    if (std::fclose(file) != 0) return absl::DataLossError(absl::StrCat(path, ": write failed"));
    return absl::OkStatus();
  }

 private:
  int width_, height_;
  std::vector<uint8_t> rgb_;
};

// 1, 2 or 5 times a power of ten, giving about `target` grid lines over `span`.
double RoundSpacing(double span, double target) {
  const double raw = span / target;
  const double base = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * base >= raw) return m * base;
  return 10.0 * base;
}

}  // namespace

absl::StatusOr<double> WriteTopViewPng(const std::string& path,
                                       const std::vector<PlotLayer>& layers, int width_px,
                                       int height_px, const PlotRaster* raster) {
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  if (raster) {
    if (raster->width <= 0 || raster->height <= 0 ||
        raster->gray.size() != size_t(raster->width) * raster->height) {
      return absl::InvalidArgumentError("the raster's size does not match its pixels");
    }
    lo = raster->origin;
    hi = raster->origin + raster->resolution * Eigen::Vector2d(raster->width, raster->height);
  }
  for (const auto& layer : layers)
    for (const auto& line : layer.polylines)
      for (const auto& p : line) {
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
  if (!lo.allFinite() || !hi.allFinite()) {
    return absl::InvalidArgumentError("nothing to plot");
  }
  const Eigen::Vector2d span = (hi - lo).cwiseMax(Eigen::Vector2d::Constant(1e-3));
  const double margin = 30.0;
  const double scale = std::min((width_px - 2 * margin) / span.x(), (height_px - 2 * margin) / span.y());
  const Eigen::Vector2d center = 0.5 * (lo + hi);
  const auto to_pixel = [&](const Eigen::Vector2d& p) {
    return Eigen::Vector2i(static_cast<int>(std::lround(width_px / 2.0 + scale * (p.x() - center.x()))),
                           static_cast<int>(std::lround(height_px / 2.0 - scale * (p.y() - center.y()))));
  };
  Canvas canvas(width_px, height_px);
  const double spacing = RoundSpacing(std::max(span.x(), span.y()), 10.0);
  const Eigen::Vector2d view_lo = center - Eigen::Vector2d(width_px, height_px) / (2 * scale);
  const Eigen::Vector2d view_hi = center + Eigen::Vector2d(width_px, height_px) / (2 * scale);
  if (raster) {
    for (int py = 0; py < height_px; ++py) {
      for (int px = 0; px < width_px; ++px) {
        // The map point under the pixel's centre, then the raster cell holding it.
        const Eigen::Vector2d p(center.x() + (px - width_px / 2.0) / scale,
                                center.y() - (py - height_px / 2.0) / scale);
        const int column = static_cast<int>(std::floor((p.x() - raster->origin.x()) / raster->resolution));
        const int from_bottom = static_cast<int>(std::floor((p.y() - raster->origin.y()) / raster->resolution));
        if (column < 0 || from_bottom < 0 || column >= raster->width || from_bottom >= raster->height) continue;
        const uint8_t g = raster->gray[size_t(raster->height - 1 - from_bottom) * raster->width + column];
        canvas.Dot(px, py, g, g, g, 1);
      }
    }
  }
  for (double x = std::ceil(view_lo.x() / spacing) * spacing; !raster && x <= view_hi.x(); x += spacing) {
    const int px = to_pixel({x, 0}).x();
    canvas.Line(px, 0, px, height_px - 1, 225, 225, 225, 1);
  }
  for (double y = std::ceil(view_lo.y() / spacing) * spacing; !raster && y <= view_hi.y(); y += spacing) {
    const int py = to_pixel({0, y}).y();
    canvas.Line(0, py, width_px - 1, py, 225, 225, 225, 1);
  }
  for (const auto& layer : layers) {
    for (const auto& line : layer.polylines) {
      for (size_t k = 0; k + 1 < line.size(); ++k) {
        const Eigen::Vector2i a = to_pixel(line[k]), b = to_pixel(line[k + 1]);
        canvas.Line(a.x(), a.y(), b.x(), b.y(), layer.r, layer.g, layer.b, layer.thickness_px);
      }
      if (line.size() == 1) {
        const Eigen::Vector2i a = to_pixel(line[0]);
        canvas.Dot(a.x(), a.y(), layer.r, layer.g, layer.b, layer.thickness_px + 2);
      }
    }
  }
  if (auto s = canvas.Save(path); !s.ok()) return s;
  return spacing;
}

}  // namespace tether::eval
