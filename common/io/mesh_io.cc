#include "common/io/mesh_io.h"

#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "common/io/file_io.h"
#include "common/io/ply_io.h"

namespace tether::io {

absl::Status WriteMeshPly(const std::string& path, const TriangleMesh& mesh,
                          const std::string& comment) {
  std::string out = absl::StrCat("ply\nformat binary_little_endian 1.0\n",
                                 comment.empty() ? "" : absl::StrCat("comment ", comment, "\n"),
                                 "element vertex ", mesh.vertices.size(),
                                 "\nproperty float x\nproperty float y\nproperty float z\n"
                                 "element face ",
                                 mesh.faces.size(),
                                 "\nproperty list uchar int vertex_indices\nend_header\n");
  const size_t header = out.size();
  out.resize(header + 12 * mesh.vertices.size() + 13 * mesh.faces.size());
  char* p = out.data() + header;
  for (const Eigen::Vector3f& v : mesh.vertices) {
    std::memcpy(p, v.data(), 12);
    p += 12;
  }
  for (const auto& face : mesh.faces) {
    *p++ = 3;
    std::memcpy(p, face.data(), 12);
    p += 12;
  }
  return WriteFile(path, out);
}

absl::StatusOr<TriangleMesh> ReadMeshPly(const std::string& path) {
  auto document = ReadPlyDocument(path);
  if (!document.ok()) return document.status();
  const PlyFile* ply = &document->file;
  const PlyHeader* header = &document->header;
  const std::string& data = ply->data;
  const auto fail = [&](const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", why));
  };
  const bool binary = header->binary;
  size_t vertex_count = 0, face_count = 0, vertex_properties = 0;
  for (const PlyElement& e : header->elements) {
    if (e.name == "vertex") {
      vertex_count = e.count;
      for (const PlyProperty& p : e.properties) {
        if (p.is_list || p.type != "float" || vertex_properties >= 3 || p.name != std::string(1, "xyz"[vertex_properties])) {
          return fail("vertices must be exactly float x, y, z");
        }
        ++vertex_properties;
      }
    } else if (e.name == "face") {
      face_count = e.count;
      for (const PlyProperty& p : e.properties) {
        if (!p.is_list || p.count_type != "uchar" || (p.type != "int" && p.type != "uint")) {
          return fail("faces must be 'list uchar int vertex_indices'");
        }
      }
    } else if (e.count > 0) {
      return fail(absl::StrCat("element ", e.name, " is not supported"));
    }
  }
  if (vertex_properties != 3) return fail("vertices must have float x, y, z");
  TriangleMesh mesh;
  mesh.vertices.resize(vertex_count);
  mesh.faces.resize(face_count);
  const auto check_face = [&](const std::array<int, 3>& face) {
    for (int i : face) {
      if (i < 0 || static_cast<size_t>(i) >= vertex_count) return false;
    }
    return true;
  };
  if (binary) {
    const char* p = data.data() + ply->body;
    const char* const stop = data.data() + data.size();
    if (static_cast<size_t>(stop - p) < 12 * vertex_count + 13 * face_count) {
      return fail("truncated");
    }
    for (auto& v : mesh.vertices) {
      std::memcpy(v.data(), p, 12);
      p += 12;
    }
    for (auto& face : mesh.faces) {
      if (*p != 3) return fail("only triangle faces are supported");
      std::memcpy(face.data(), p + 1, 12);
      p += 13;
      if (!check_face(face)) return fail("face index out of range");
    }
  } else {
    std::istringstream body(data.substr(ply->body));
    for (auto& v : mesh.vertices) {
      if (!(body >> v.x() >> v.y() >> v.z())) return fail("truncated vertex list");
    }
    for (auto& face : mesh.faces) {
      int n = 0;
      if (!(body >> n >> face[0] >> face[1] >> face[2]) || n != 3) {
        return fail("only triangle faces are supported");
      }
      if (!check_face(face)) return fail("face index out of range");
    }
  }
  return mesh;
}

}  // namespace tether::io
