#include "common/io/point_cloud_io.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <functional>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace tether::io {
namespace {

absl::StatusOr<std::string> Slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// LZF decompression (the format of liblzf, used by PCD's binary_compressed): a control byte
// below 32 starts a literal run of ctrl + 1 bytes; otherwise it is a back reference of length
// (ctrl >> 5) + 2 (7 means: add the next byte) at distance ((ctrl & 31) << 8) + next byte + 1.
bool LzfDecompress(const unsigned char* in, size_t in_size, unsigned char* out, size_t out_size) {
  size_t ip = 0, op = 0;
  while (ip < in_size) {
    unsigned ctrl = in[ip++];
    if (ctrl < 32) {
      const size_t len = ctrl + 1;
      if (ip + len > in_size || op + len > out_size) return false;
      std::memcpy(out + op, in + ip, len);
      ip += len;
      op += len;
    } else {
      size_t len = ctrl >> 5;
      if (len == 7) {
        if (ip >= in_size) return false;
        len += in[ip++];
      }
      if (ip >= in_size) return false;
      const size_t back = ((ctrl & 0x1f) << 8) + in[ip++] + 1;
      len += 2;
      if (back > op || op + len > out_size) return false;
      for (size_t k = 0; k < len; ++k, ++op) out[op] = out[op - back];  // may overlap
    }
  }
  return op == out_size;
}

}  // namespace

namespace {

// A PCD header: its fields and where the data starts.
struct PcdHeader {
  std::vector<std::string> fields;
  std::vector<int> sizes, counts;
  std::vector<char> types;
  size_t points = 0;
  size_t data_offset = 0;  // the first byte after the DATA line
  std::string data_kind;   // ascii, binary, binary_compressed
  int x = -1, y = -1, z = -1;  // the coordinates' fields
  std::vector<size_t> field_offset;  // within a point (binary)
  size_t stride = 0;                 // bytes per point (binary)

  // Field k's value at p, as a float.
  float Value(const unsigned char* p, int k) const {
    if (sizes[k] == 8) {
      double v;
      std::memcpy(&v, p, 8);
      return static_cast<float>(v);
    }
    float v;
    std::memcpy(&v, p, 4);
    return v;
  }
};

absl::StatusOr<PcdHeader> ReadPcdHeader(const std::string& data, const std::function<absl::Status(const std::string&)>& fail) {
  PcdHeader h;
  size_t offset = 0;
  while (offset < data.size() && h.data_kind.empty()) {
    size_t end = data.find('\n', offset);
    if (end == std::string::npos) return fail("header has no DATA line");
    std::istringstream line(data.substr(offset, end - offset));
    offset = end + 1;
    std::string key;
    line >> key;
    if (key.empty() || key[0] == '#') continue;
    std::string word;
    if (key == "FIELDS") {
      while (line >> word) h.fields.push_back(word);
    } else if (key == "SIZE") {
      int v;
      while (line >> v) h.sizes.push_back(v);
    } else if (key == "TYPE") {
      while (line >> word) h.types.push_back(word[0]);
    } else if (key == "COUNT") {
      int v;
      while (line >> v) h.counts.push_back(v);
    } else if (key == "POINTS") {
      line >> h.points;
    } else if (key == "DATA") {
      line >> h.data_kind;
    }
  }
  h.data_offset = offset;
  if (h.counts.empty()) h.counts.assign(h.fields.size(), 1);
  if (h.fields.empty() || h.sizes.size() != h.fields.size() || h.types.size() != h.fields.size() ||
      h.counts.size() != h.fields.size()) {
    return fail("FIELDS, SIZE, TYPE and COUNT disagree");
  }
  h.field_offset.resize(h.fields.size());
  for (size_t k = 0; k < h.fields.size(); ++k) {
    h.field_offset[k] = h.stride;
    h.stride += static_cast<size_t>(h.sizes[k]) * h.counts[k];
  }
  for (size_t k = 0; k < h.fields.size(); ++k) {
    if (h.fields[k] == "x") h.x = int(k);
    if (h.fields[k] == "y") h.y = int(k);
    if (h.fields[k] == "z") h.z = int(k);
  }
  if (h.x < 0 || h.y < 0 || h.z < 0) return fail("no x, y, z fields");
  for (int k : {h.x, h.y, h.z}) {
    if (h.types[k] != 'F' || (h.sizes[k] != 4 && h.sizes[k] != 8)) return fail("x, y, z must be float");
  }
  return h;
}

}  // namespace

absl::StatusOr<PointCloud> ReadPcd(const std::string& path) {
  auto data = Slurp(path);
  if (!data.ok()) return data.status();
  const auto fail = [&](const std::string& why) { return absl::InvalidArgumentError(absl::StrCat(path, ": ", why)); };
  auto header = ReadPcdHeader(*data, fail);
  if (!header.ok()) return header.status();
  const PcdHeader& h = *header;
  const size_t offset = h.data_offset, points = h.points, stride = h.stride;
  PointCloud cloud;
  cloud.points.reserve(points);
  const auto keep = [&](float x, float y, float z) {
    if (std::isfinite(x) && std::isfinite(y) && std::isfinite(z)) cloud.points.emplace_back(x, y, z);
  };
  if (h.data_kind == "ascii") {
    std::istringstream body(data->substr(offset));
    size_t values_per_point = 0;
    for (int c : h.counts) values_per_point += c;
    std::vector<size_t> first_value(h.fields.size());
    for (size_t k = 0, v = 0; k < h.fields.size(); v += h.counts[k], ++k) first_value[k] = v;
    std::vector<std::string> tokens(values_per_point);
    for (size_t i = 0; i < points; ++i) {
      for (auto& t : tokens)
        if (!(body >> t)) return fail(absl::StrCat("point ", i, " is incomplete"));
      const auto f = [&](int k) { return std::strtof(tokens[first_value[k]].c_str(), nullptr); };
      keep(f(h.x), f(h.y), f(h.z));
    }
  } else if (h.data_kind == "binary") {
    if (data->size() < offset + points * stride) return fail("truncated binary data");
    const auto* base = reinterpret_cast<const unsigned char*>(data->data() + offset);
    for (size_t i = 0; i < points; ++i) {
      const unsigned char* p = base + i * stride;
      keep(h.Value(p + h.field_offset[h.x], h.x), h.Value(p + h.field_offset[h.y], h.y),
           h.Value(p + h.field_offset[h.z], h.z));
    }
  } else if (h.data_kind == "binary_compressed") {
    uint32_t compressed = 0, raw = 0;
    if (data->size() < offset + 8) return fail("truncated compressed header");
    std::memcpy(&compressed, data->data() + offset, 4);
    std::memcpy(&raw, data->data() + offset + 4, 4);
    if (data->size() < offset + 8 + compressed || raw != points * stride) {
      return fail("compressed sizes do not match the header");
    }
    std::vector<unsigned char> soa(raw);
    if (!LzfDecompress(reinterpret_cast<const unsigned char*>(data->data() + offset + 8), compressed, soa.data(),
                       soa.size())) {
      return fail("corrupt LZF data");
    }
    // Decompressed data is field-major: all x, then all y, ...
    std::vector<size_t> field_start(h.fields.size());
    for (size_t k = 0, start = 0; k < h.fields.size(); ++k) {
      field_start[k] = start;
      start += points * static_cast<size_t>(h.sizes[k]) * h.counts[k];
    }
    for (size_t i = 0; i < points; ++i) {
      const auto at = [&](int k) {
        return h.Value(soa.data() + field_start[k] + i * static_cast<size_t>(h.sizes[k]) * h.counts[k], k);
      };
      keep(at(h.x), at(h.y), at(h.z));
    }
  } else {
    return fail(absl::StrCat("DATA ", h.data_kind, " is not supported"));
  }
  return cloud;
}

absl::StatusOr<PointCloud> ReadKittiBin(const std::string& path) {
  auto data = Slurp(path);
  if (!data.ok()) return data.status();
  if (data->size() % 16 != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": size ", data->size(), " is not a multiple of 16 bytes (x y z r)"));
  }
  PointCloud cloud;
  const size_t n = data->size() / 16;
  cloud.points.resize(n);
  for (size_t i = 0; i < n; ++i) std::memcpy(cloud.points[i].data(), data->data() + 16 * i, 12);
  return cloud;
}

absl::StatusOr<PointCloud> ReadPointCloud(const std::string& path) {
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext == ".pcd") return ReadPcd(path);
  if (ext == ".bin") return ReadKittiBin(path);
  if (ext == ".ply") return ReadPly(path);
  return absl::InvalidArgumentError(absl::StrCat(path, ": unknown point-cloud extension '", ext,
                                                 "' (.pcd, .ply, .bin)"));
}

absl::StatusOr<std::vector<std::string>> ListScans(const std::string& folder) {
  std::error_code ec;
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(folder, ec)) {
    const std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".pcd" || ext == ".ply" || ext == ".bin")) {
      files.push_back(e.path().string());
    }
  }
  if (ec) return absl::NotFoundError(absl::StrCat(folder, ": ", ec.message()));
  std::sort(files.begin(), files.end(), [](const std::string& a, const std::string& b) {
    return NaturalLess(std::filesystem::path(a).filename().string(),
                       std::filesystem::path(b).filename().string());
  });
  return files;
}

bool NaturalLess(std::string_view a, std::string_view b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])) != 0;
    const bool db = std::isdigit(static_cast<unsigned char>(b[j])) != 0;
    if (da && db) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare the runs as numbers: without leading zeros, the longer is larger.
      size_t ia = i, jb = j;
      while (ia + 1 < ie && a[ia] == '0') ++ia;
      while (jb + 1 < je && b[jb] == '0') ++jb;
      const std::string_view na = a.substr(ia, ie - ia), nb = b.substr(jb, je - jb);
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      if (ie - i != je - j) return ie - i < je - j;  // equal values: fewer leading zeros first
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

}  // namespace tether::io
