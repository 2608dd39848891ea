#include "common/io/ply_io.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "common/io/file_io.h"

namespace tether::io {

absl::Status WritePly(const std::string& path, const PointCloud& cloud) {
  const bool has_t = !cloud.time_offsets_s.empty();
  const bool has_ring = !cloud.rings.empty();
  if ((has_t && cloud.time_offsets_s.size() != cloud.points.size()) ||
      (has_ring && cloud.rings.size() != cloud.points.size())) {
    return absl::InvalidArgumentError("per-point fields must match the point count");
  }
  std::string out = absl::StrCat(
      "ply\nformat binary_little_endian 1.0\ncomment stamp_ns ", cloud.stamp_ns,
      "\ncomment frame sensor\nelement vertex ", cloud.points.size(),
      "\nproperty float x\nproperty float y\nproperty float z\n", has_t ? "property float t\n" : "",
      has_ring ? "property ushort ring\n" : "", "end_header\n");
  const size_t record = 12 + (has_t ? 4 : 0) + (has_ring ? 2 : 0);
  const size_t header = out.size();
  out.resize(header + record * cloud.points.size());
  char* p = out.data() + header;
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    std::memcpy(p, cloud.points[i].data(), 12);
    p += 12;
    if (has_t) {
      std::memcpy(p, &cloud.time_offsets_s[i], 4);
      p += 4;
    }
    if (has_ring) {
      std::memcpy(p, &cloud.rings[i], 2);
      p += 2;
    }
  }
  return WriteFile(path, out);
}

absl::StatusOr<PlyFile> ReadPlyFile(const std::string& path) {
  auto file = ReadFile(path);
  if (!file.ok()) return file.status();
  const size_t end = file->find("end_header\n");
  if (file->compare(0, 4, "ply\n") != 0 || end == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a PLY file"));
  }
  PlyFile ply;
  ply.header = file->substr(0, end);
  ply.body = end + 11;
  ply.data = std::move(*file);
  return ply;
}

absl::StatusOr<PlyHeader> ParsePlyHeader(const PlyFile& ply, const std::string& path) {
  const auto fail = [&](const std::string& why) { return absl::InvalidArgumentError(absl::StrCat(path, ": ", why)); };
  std::istringstream header(ply.header);
  std::string line;
  size_t line_number = 0;
  PlyHeader h;
  while (std::getline(header, line)) {
    ++line_number;
    std::istringstream words(line);
    std::string w;
    words >> w;
    if (w == "format") {
      std::string kind;
      words >> kind;
      if (kind == "binary_little_endian") h.binary = true;
      else if (kind != "ascii") return fail(absl::StrCat("header line ", line_number, ": format ", kind, " is not supported"));
    } else if (w == "comment") {
      std::string key, value;
      words >> key >> value;
      h.comments.emplace_back(key, value);
    } else if (w == "element") {
      PlyElement e;
      words >> e.name >> e.count;
      h.elements.push_back(std::move(e));
    } else if (w == "property") {
      if (h.elements.empty()) return fail(absl::StrCat("header line ", line_number, ": a property outside an element"));
      PlyProperty p;
      words >> p.type;
      if (p.type == "list") {
        p.is_list = true;
        words >> p.count_type >> p.type;
      }
      words >> p.name;
      h.elements.back().properties.push_back(std::move(p));
    }
  }
  return h;
}

absl::StatusOr<PlyDocument> ReadPlyDocument(const std::string& path) {
  auto file = ReadPlyFile(path);
  if (!file.ok()) return file.status();
  auto header = ParsePlyHeader(*file, path);
  if (!header.ok()) return header.status();
  return PlyDocument{std::move(*file), std::move(*header)};
}

size_t PlyTypeSize(const std::string& type) {
  if (type == "double" || type == "float64") return 8;
  if (type == "float" || type == "float32" || type == "int" || type == "uint" || type == "int32" || type == "uint32") return 4;
  if (type == "short" || type == "ushort" || type == "int16" || type == "uint16") return 2;
  return 1;
}

absl::StatusOr<PointCloud> ReadPly(const std::string& path) {
  auto document = ReadPlyDocument(path);
  if (!document.ok()) return document.status();
  const PlyFile* ply = &document->file;
  const PlyHeader* header = &document->header;
  const std::string& data = ply->data;
  const auto fail = [&](const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", why));
  };
  const bool binary = header->binary;
  PointCloud cloud;
  for (const auto& [key, value] : header->comments) {
    if (key == "stamp_ns") cloud.stamp_ns = std::strtoll(value.c_str(), nullptr, 10);
  }
  // The vertices; elements after them (faces) are ignored, before them they would shift data.
  const PlyElement* vertices = nullptr;
  for (const PlyElement& e : header->elements) {
    if (e.name == "vertex") {
      vertices = &e;
      break;
    }
    if (e.count > 0) return fail("an element precedes the vertices");
  }
  if (vertices == nullptr) return fail("vertices lack x, y or z");
  const size_t count = vertices->count;
  struct Property {
    std::string name;
    size_t offset, size;
    bool is_double;
  };
  std::vector<Property> props;
  size_t record = 0;
  for (const PlyProperty& p : vertices->properties) {
    if (p.is_list) return fail("list properties on vertices are not supported");
    const size_t size = PlyTypeSize(p.type);
    props.push_back({p.name, record, size, size == 8});
    record += size;
  }
  int ix = -1, iy = -1, iz = -1, it = -1, iring = -1;
  for (size_t k = 0; k < props.size(); ++k) {
    if (props[k].name == "x") ix = int(k);
    if (props[k].name == "y") iy = int(k);
    if (props[k].name == "z") iz = int(k);
    if (props[k].name == "t") it = int(k);
    if (props[k].name == "ring") iring = int(k);
  }
  if (ix < 0 || iy < 0 || iz < 0) return fail("vertices lack x, y or z");
  cloud.points.reserve(count);
  if (binary) {
    const size_t body = ply->body;
    if (data.size() < body + count * record) {
      return fail(absl::StrCat("truncated: ", count, " vertices need ", count * record,
                               " bytes, found ", data.size() - body));
    }
    const auto read_float = [&](const char* rec, const Property& p) {
      if (p.is_double) {
        double v;
        std::memcpy(&v, rec + p.offset, 8);
        return static_cast<float>(v);
      }
      float v;
      std::memcpy(&v, rec + p.offset, 4);
      return v;
    };
    for (size_t i = 0; i < count; ++i) {
      const char* rec = data.data() + body + i * record;
      cloud.points.emplace_back(read_float(rec, props[ix]), read_float(rec, props[iy]),
                                read_float(rec, props[iz]));
      if (it >= 0) cloud.time_offsets_s.push_back(read_float(rec, props[it]));
      if (iring >= 0 && props[iring].size == 2) {
        uint16_t r;
        std::memcpy(&r, rec + props[iring].offset, 2);
        cloud.rings.push_back(r);
      }
    }
  } else {
    std::istringstream body(data.substr(ply->body));
    for (size_t i = 0; i < count; ++i) {
      std::vector<double> v(props.size());
      for (double& x : v)
        if (!(body >> x)) return fail(absl::StrCat("vertex ", i, " is incomplete"));
      cloud.points.emplace_back(float(v[ix]), float(v[iy]), float(v[iz]));
      if (it >= 0) cloud.time_offsets_s.push_back(float(v[it]));
      if (iring >= 0) cloud.rings.push_back(uint16_t(v[iring]));
    }
  }
  return cloud;
}

}  // namespace tether::io
