#include "common/graph/g2o_io.h"

#include <Eigen/Cholesky>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/string_view.h"
#include "common/graph/information.h"
#include "common/io/file_io.h"
#include "common/io/trajectory_io.h"

namespace tether::graph {
namespace {

constexpr size_t kMaxReportedProblems = 5;

bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

// Splits `line` at blanks into *tokens (cleared first; reused from line to line, so that a
// file's lines allocate nothing).
void Tokenize(absl::string_view line, std::vector<absl::string_view>* tokens_out) {
  std::vector<absl::string_view>& tokens = *tokens_out;
  tokens.clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && IsSpace(line[i])) ++i;
    const size_t start = i;
    while (i < line.size() && !IsSpace(line[i])) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
}

bool ParseDouble(absl::string_view token, double* value) {
  const char* end = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(token.data(), end, *value);
  return ec == std::errc() && ptr == end;
}

bool ParseId(absl::string_view token, uint64_t* value) {
  const char* end = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(token.data(), end, *value);
  return ec == std::errc() && ptr == end;
}

// Fills a symmetric matrix from its upper triangle given row by row.
Eigen::MatrixXd FromUpperTriangle(const double* values, int dim) {
  Eigen::MatrixXd m(dim, dim);
  int k = 0;
  for (int r = 0; r < dim; ++r)
    for (int c = r; c < dim; ++c) m(r, c) = m(c, r) = values[k++];
  return m;
}

class Parser {
 public:
  Parser(std::string source, const G2oReadOptions& options)
      : source_(source), options_(options) {}

  absl::Status ParseLine(absl::string_view line, size_t line_number) {
    line_number_ = line_number;
    Tokenize(line, &tokens_);
    const std::vector<absl::string_view>& tokens = tokens_;
    if (tokens.empty() || tokens[0][0] == '#') return absl::OkStatus();
    const absl::string_view tag = tokens[0];
    if (tag == "VERTEX_SE2") return ParseVertex(tokens, /*planar=*/true);
    if (tag == "VERTEX_SE3:QUAT") return ParseVertex(tokens, /*planar=*/false);
    if (tag == "EDGE_SE2") return ParseEdge(tokens, /*planar=*/true);
    if (tag == "EDGE_SE3:QUAT") return ParseEdge(tokens, /*planar=*/false);
    if (tag == "FIX") {
      for (size_t i = 1; i < tokens.size(); ++i) {
        uint64_t id;
        if (!ParseId(tokens[i], &id)) return Error(absl::StrCat("bad node id '", tokens[i], "'"));
        out_.fixed_ids.push_back(id);
      }
      return absl::OkStatus();
    }
    return Error(absl::StrCat("unsupported record '", tag,
                              "' (supported: VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, "
                              "EDGE_SE3:QUAT, FIX)"));
  }

  absl::StatusOr<G2oGraph> Finish() {
    if (out_.graph.edges.empty() && out_.graph.nodes.empty()) {
      return absl::InvalidArgumentError(absl::StrCat(source_, ": no vertices or edges"));
    }
    for (const uint64_t id : out_.fixed_ids) {
      if (!out_.graph.FindNode(id)) {
        return absl::InvalidArgumentError(
            absl::StrCat(source_, ": FIX names node ", id, ", which no vertex or edge has"));
      }
    }
    if (out_.report.non_positive_definite > 0 &&
        options_.information_policy == InformationPolicy::kRefuse) {
      std::string message = absl::StrCat(
          source_, ": ", out_.report.non_positive_definite, " of ", out_.report.edges,
          " information matrices are not positive definite (use the repair option to project "
          "each to the nearest positive-definite matrix); first: ");
      for (size_t i = 0; i < out_.report.problems.size(); ++i) {
        absl::StrAppend(&message, i ? "; " : "", out_.report.problems[i]);
      }
      return absl::InvalidArgumentError(message);
    }
    // Duplicated edges: the same (from, to) pair more than once.
    std::sort(endpoint_pairs_.begin(), endpoint_pairs_.end());
    out_.report.duplicate_edges = static_cast<size_t>(
        endpoint_pairs_.end() - std::unique(endpoint_pairs_.begin(), endpoint_pairs_.end()));
    out_.report.nodes_without_vertex = 0;
    for (bool has : out_.has_initial_pose) out_.report.nodes_without_vertex += has ? 0 : 1;
    ClassifyEdges();
    return std::move(out_);
  }

 private:
  // g2o records no edge kinds: an edge from a node to one of the next two in id order is
  // odometry (to == from + 1 or from + 2 in the standard datasets; Tether's node ids step by
  // more), the rest loops. Two, because scan-matching frontends register a keyframe against the
  // one before the previous where the previous did not match (cubicle's 1528 such edges, intel's
  // 4): a sequential measurement, never a loop closure, which by Tether's own candidate rule
  // needs a separation in path (frontend/loops/loop_closer.h).
  void ClassifyEdges() {
    std::vector<uint64_t> ids;
    ids.reserve(out_.graph.nodes.size());
    for (const Node& n : out_.graph.nodes) ids.push_back(n.id);
    std::sort(ids.begin(), ids.end());
    for (Edge& e : out_.graph.edges) {
      const auto at = std::lower_bound(ids.begin(), ids.end(), e.from_id);
      const auto after = [&](ptrdiff_t steps) {
        return at != ids.end() && ids.end() - at > steps && *(at + steps) == e.to_id;
      };
      e.kind = after(1) || after(2) ? EdgeKind::kOdometry : EdgeKind::kLoop;
    }
  }

  absl::Status Error(absl::string_view what) const {
    return absl::InvalidArgumentError(absl::StrCat(source_, ":", line_number_, ": ", what));
  }

  absl::Status CheckDimension(bool planar) {
    if (dimension_known_ && planar != planar_) {
      return Error("mixes SE2 and SE3 records; a g2o file must be all 2D or all 3D");
    }
    dimension_known_ = true;
    planar_ = planar;
    return absl::OkStatus();
  }

  absl::Status ParseNumbers(const std::vector<absl::string_view>& tokens, size_t first,
                            size_t count, double* values) const {
    if (tokens.size() != first + count) {
      return Error(absl::StrCat(tokens[0], " needs ", first + count - 1, " fields, found ",
                                tokens.size() - 1));
    }
    for (size_t i = 0; i < count; ++i) {
      if (!ParseDouble(tokens[first + i], &values[i])) {
        return Error(absl::StrCat("field ", first + i, " '", tokens[first + i],
                                  "' is not a number"));
      }
      if (!std::isfinite(values[i])) {
        return Error(absl::StrCat("field ", first + i, " is not finite"));
      }
    }
    return absl::OkStatus();
  }

  absl::StatusOr<Eigen::Quaterniond> ParseQuaternion(const double* xyzw) const {
    Eigen::Quaterniond q(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    if (q.norm() < 1e-6) return Error("quaternion has zero norm");
    return q.normalized();
  }

  // Finds or creates the node for `id`; nodes first seen in an edge have no initial pose yet.
  size_t NodeFor(uint64_t id, bool planar) {
    auto it = out_.graph.node_index.find(id);
    if (it != out_.graph.node_index.end()) return it->second;
    Node node;
    node.id = id;
    node.trajectory = options_.trajectory;
    node.planar = planar;
    out_.graph.AddNode(std::move(node));
    out_.has_initial_pose.push_back(false);
    return out_.graph.nodes.size() - 1;
  }

  absl::Status ParseVertex(const std::vector<absl::string_view>& tokens, bool planar) {
    if (auto s = CheckDimension(planar); !s.ok()) return s;
    if (tokens.size() < 2) return Error("missing vertex id");
    uint64_t id;
    if (!ParseId(tokens[1], &id)) return Error(absl::StrCat("bad vertex id '", tokens[1], "'"));
    double v[7];
    Pose3 pose;
    if (planar) {
      if (auto s = ParseNumbers(tokens, 2, 3, v); !s.ok()) return s;
      pose = PoseFromPlanar(v[0], v[1], v[2]);
    } else {
      if (auto s = ParseNumbers(tokens, 2, 7, v); !s.ok()) return s;
      auto q = ParseQuaternion(v + 3);
      if (!q.ok()) return q.status();
      pose = Pose3{*q, Eigen::Vector3d(v[0], v[1], v[2])};
    }
    const size_t index = NodeFor(id, planar);
    if (out_.has_initial_pose[index]) return Error(absl::StrCat("vertex ", id, " defined twice"));
    out_.graph.nodes[index].T_map_node = pose;
    out_.has_initial_pose[index] = true;
    ++out_.report.vertices;
    return absl::OkStatus();
  }

  absl::Status ParseEdge(const std::vector<absl::string_view>& tokens, bool planar) {
    if (auto s = CheckDimension(planar); !s.ok()) return s;
    if (tokens.size() < 3) return Error("missing edge endpoints");
    uint64_t from, to;
    if (!ParseId(tokens[1], &from) || !ParseId(tokens[2], &to)) {
      return Error("bad edge endpoint id");
    }
    if (from == to) return Error(absl::StrCat("self-edge on node ", from));
    Edge edge;
    edge.id = out_.graph.edges.size();
    edge.from_id = from;
    edge.to_id = to;
    edge.planar = planar;
    edge.kind = EdgeKind::kLoop;  // ClassifyEdges decides once every node is known
    double v[28];
    if (planar) {
      if (auto s = ParseNumbers(tokens, 3, 3 + 6, v); !s.ok()) return s;
      edge.T_from_to = PoseFromPlanar(v[0], v[1], v[2]);
      edge.information = FromUpperTriangle(v + 3, 3);
    } else {
      if (auto s = ParseNumbers(tokens, 3, 7 + 21, v); !s.ok()) return s;
      auto q = ParseQuaternion(v + 3);
      if (!q.ok()) return q.status();
      edge.T_from_to = Pose3{*q, Eigen::Vector3d(v[0], v[1], v[2])};
      edge.information = FromUpperTriangle(v + 7, 6);
    }
    // Positive definite as the validators test it (a Cholesky factorisation that succeeds):
    // the smallest eigenvalue can be positive yet too small for one.
    const auto factorises = [](const Eigen::MatrixXd& m) {
      if (!m.allFinite()) return false;
      // Fixed sizes: the file's every edge is checked, and a dynamic LLT allocates.
      if (m.rows() == 6) return Eigen::LLT<Eigen::Matrix<double, 6, 6>>(m).info() == Eigen::Success;
      if (m.rows() == 3) return Eigen::LLT<Eigen::Matrix3d>(m).info() == Eigen::Success;
      return Eigen::LLT<Eigen::MatrixXd>(m).info() == Eigen::Success;
    };
    if (!factorises(edge.information)) {
      ++out_.report.non_positive_definite;
      if (out_.report.problems.size() < kMaxReportedProblems) {
        out_.report.problems.push_back(absl::StrFormat(
            "line %d: edge %d -> %d, smallest eigenvalue %.6g", line_number_, from, to,
            MinEigenvalue(edge.information)));
      }
      if (options_.information_policy == InformationPolicy::kRepair) {
        edge.information = NearestPositiveDefinite(edge.information);
        // Eigenvalues are clipped relative to the largest: a matrix with no positive (or no
        // finite) eigenvalue has nothing to keep, and no repair makes it an information.
        if (!factorises(edge.information)) {
          return Error(absl::StrFormat("edge %d -> %d: information has no positive eigenvalue to repair from",
                                       from, to));
        }
        ++out_.report.repaired_information;
      }
    }
    endpoint_pairs_.emplace_back(from, to);
    NodeFor(from, planar);
    NodeFor(to, planar);
    out_.graph.edges.push_back(std::move(edge));
    ++out_.report.edges;
    return absl::OkStatus();
  }

  std::string source_;
  G2oReadOptions options_;
  G2oGraph out_;
  size_t line_number_ = 0;
  bool dimension_known_ = false;
  bool planar_ = false;
  std::vector<std::pair<uint64_t, uint64_t>> endpoint_pairs_;
  std::vector<absl::string_view> tokens_;
};

// Appends " value" in the shortest form that reads back to the same double.
void AppendNumber(std::string* out, double value) {
  char buffer[32];
  buffer[0] = ' ';
  const auto result = std::to_chars(buffer + 1, buffer + sizeof buffer, value);
  out->append(buffer, result.ptr);
}
void AppendNumber(std::string* out, uint64_t value) {
  char buffer[24];
  buffer[0] = ' ';
  const auto result = std::to_chars(buffer + 1, buffer + sizeof buffer, value);
  out->append(buffer, result.ptr);
}
void AppendPose(std::string* out, const Pose3& T) {
  for (int i = 0; i < 3; ++i) AppendNumber(out, T.translation[i]);
  for (int i = 0; i < 4; ++i) AppendNumber(out, T.rotation.coeffs()[i]);  // x, y, z, w
}
void AppendPlanar(std::string* out, const Pose3& T) {
  const Eigen::Vector3d xyt = PlanarFromPose(T);
  for (int i = 0; i < 3; ++i) AppendNumber(out, xyt[i]);
}

void AppendUpperTriangle(std::string* out, const Eigen::MatrixXd& m) {
  for (int r = 0; r < m.rows(); ++r)
    for (int c = r; c < m.cols(); ++c) AppendNumber(out, m(r, c));
}

}  // namespace

absl::StatusOr<G2oGraph> ReadG2o(std::string_view text, std::string_view source,
                                 const G2oReadOptions& options) {
  Parser parser(std::string(source), options);
  size_t line_number = 0;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    ++line_number;
    const absl::string_view line(text.data() + start, end - start);
    if (auto s = parser.ParseLine(line, line_number); !s.ok()) return s;
    if (end == text.size()) break;
    start = end + 1;
  }
  return parser.Finish();
}

absl::StatusOr<std::string> ReadTextFile(const std::string& path) { return io::ReadFile(path); }

absl::Status WriteTextFile(const std::string& path, std::string_view text) {
  return io::WriteFile(path, text);
}

absl::StatusOr<G2oGraph> ReadG2oFile(const std::string& path, const G2oReadOptions& options) {
  auto text = ReadTextFile(path);
  if (!text.ok()) return text.status();
  return ReadG2o(*text, path, options);
}

std::string WriteG2o(const PoseGraph& graph) {
  std::string out;
  out.reserve(graph.nodes.size() * 80 + graph.edges.size() * 200);
  for (const Node& n : graph.nodes) {
    out += n.planar ? "VERTEX_SE2" : "VERTEX_SE3:QUAT";
    AppendNumber(&out, n.id);
    n.planar ? AppendPlanar(&out, n.T_map_node) : AppendPose(&out, n.T_map_node);
    out += '\n';
  }
  for (const Edge& e : graph.edges) {
    if (e.kind == EdgeKind::kPrior) continue;  // g2o has no unary edge in these record types
    out += e.planar ? "EDGE_SE2" : "EDGE_SE3:QUAT";
    AppendNumber(&out, e.from_id);
    AppendNumber(&out, e.to_id);
    e.planar ? AppendPlanar(&out, e.T_from_to) : AppendPose(&out, e.T_from_to);
    AppendUpperTriangle(&out, e.information);
    out += '\n';
  }
  return out;
}

std::string WriteTum(const std::vector<Node>& nodes) {
  std::string out;
  for (const Node& n : nodes) {
    // Stamps in seconds with nanosecond digits, exactly: integer part, then 9 digits.
    const int64_t s = n.stamp_ns / 1'000'000'000, ns = n.stamp_ns % 1'000'000'000;
    absl::StrAppendFormat(&out, "%s%d.%09d", n.stamp_ns < 0 && s == 0 ? "-" : "", s,
                          ns < 0 ? -ns : ns);
    AppendPose(&out, n.T_map_node);
    out += '\n';
  }
  return out;
}

namespace {

void AppendJsonMatrix(std::string* out, const Eigen::MatrixXd& m) {
  // Column-major, as Open3D reads Eigen matrices.
  *out += '[';
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    if (i) *out += ',';
    std::string number;
    AppendNumber(&number, m.data()[i]);
    out->append(number, 1, std::string::npos);
  }
  *out += ']';
}

Eigen::Matrix4d Homogeneous(const Pose3& T) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = T.rotation.toRotationMatrix();
  m.topRightCorner<3, 1>() = T.translation;
  return m;
}

}  // namespace

std::string WriteOpen3dPoseGraph(const PoseGraph& graph) {
  std::string out = "{\n\"class_name\": \"PoseGraph\", \"version_major\": 1, \"version_minor\": 0,\n\"tether_node_ids\": [";
  for (size_t i = 0; i < graph.nodes.size(); ++i) absl::StrAppend(&out, i ? "," : "", graph.nodes[i].id);
  out += "],\n\"nodes\": [\n";
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    out += R"({"class_name": "PoseGraphNode", "version_major": 1, "version_minor": 0, "pose": )";
    AppendJsonMatrix(&out, Homogeneous(graph.nodes[i].T_map_node));
    out += i + 1 < graph.nodes.size() ? "},\n" : "}\n";
  }
  out += "],\n\"edges\": [\n";
  bool first = true;
  for (const Edge& e : graph.edges) {
    if (e.kind == EdgeKind::kPrior) continue;  // Open3D's graphs have no unary edges
    const auto from = graph.node_index.find(e.from_id), to = graph.node_index.find(e.to_id);
    if (from == graph.node_index.end() || to == graph.node_index.end()) continue;
    // Ours: [t; r] (planar: x, y, yaw); Open3D's: [r; t].
    Matrix6d info = Matrix6d::Zero();
    if (e.planar) {
      const int map_index[3] = {3, 4, 2};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) info(map_index[r], map_index[c]) = e.information(r, c);
      info(0, 0) = info(1, 1) = info(5, 5) = 1e6;
    } else {
      for (int r = 0; r < 6; ++r)
        for (int c = 0; c < 6; ++c) info((r + 3) % 6, (c + 3) % 6) = e.information(r, c);
    }
    const bool uncertain = e.kind == EdgeKind::kLoop || e.kind == EdgeKind::kInterRobot;
    absl::StrAppend(&out, first ? "" : ",\n",
                    R"({"class_name": "PoseGraphEdge", "version_major": 1, "version_minor": 0, )",
                    R"("source_node_id": )", to->second, R"(, "target_node_id": )", from->second,
                    R"(, "uncertain": )", uncertain ? "true" : "false", R"(, "confidence": 1.0, "transformation": )");
    AppendJsonMatrix(&out, Homogeneous(e.T_from_to));
    out += R"(, "information": )";
    AppendJsonMatrix(&out, info);
    out += '}';
    first = false;
  }
  out += "\n]\n}\n";
  return out;
}

std::string WriteKitti(const std::vector<Node>& nodes) {
  std::string out;
  for (const Node& n : nodes) absl::StrAppend(&out, io::FormatKittiPose(n.T_map_node), "\n");
  return out;
}

}  // namespace tether::graph
