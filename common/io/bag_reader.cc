#include "common/io/bag_reader.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/io/point_cloud_io.h"

namespace tether::io {
namespace {

namespace fs = std::filesystem;

bool EndsWith(const std::string& s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool IsBagFileName(const std::string& name) {
  return EndsWith(name, ".bag") || EndsWith(name, ".db3") || EndsWith(name, ".mcap");
}

absl::StatusOr<std::unique_ptr<BagReader>> OpenFile(const std::string& path) {
  if (EndsWith(path, ".db3")) return OpenRosbag2Sqlite(path);
  if (EndsWith(path, ".mcap")) return OpenMcap(path);
  if (EndsWith(path, ".bag")) return OpenRos1Bag(path);
  // By contents: "#ROSBAG V2.0", the MCAP magic, "SQLite format 3".
  std::ifstream in(path, std::ios::binary);
  char head[16] = {};
  in.read(head, sizeof head);
  const std::string start(head, static_cast<size_t>(in.gcount()));
  if (start.rfind("#ROSBAG", 0) == 0) return OpenRos1Bag(path);
  if (start.rfind("\x89MCAP", 0) == 0) return OpenMcap(path);
  if (start.rfind("SQLite format 3", 0) == 0) return OpenRosbag2Sqlite(path);
  return absl::InvalidArgumentError(absl::StrCat(path, ": not a ROS 1 bag, an MCAP file or a rosbag2 sqlite3 file"));
}

// The storage files of a rosbag2 folder: metadata.yaml's relative_file_paths, else the .db3 and
// .mcap files in it, in natural order.
std::vector<std::string> FilesOfFolder(const fs::path& folder) {
  std::vector<std::string> files;
  std::ifstream metadata(folder / "metadata.yaml");
  std::string line;
  bool in_list = false;
  while (std::getline(metadata, line)) {
    const size_t text = line.find_first_not_of(' ');
    if (text == std::string::npos) continue;
    if (line.compare(text, 19, "relative_file_paths") == 0) {
      in_list = true;
      continue;
    }
    if (!in_list) continue;
    if (line.compare(text, 2, "- ") != 0) {
      in_list = false;
      continue;
    }
    std::string name = line.substr(text + 2);
    while (!name.empty() && (name.back() == ' ' || name.back() == '\r')) name.pop_back();
    if (name.size() >= 2 && (name.front() == '"' || name.front() == '\'')) name = name.substr(1, name.size() - 2);
    if (!name.empty()) files.push_back((folder / name).string());
  }
  if (!files.empty()) return files;
  std::error_code error;
  for (const fs::directory_entry& e : fs::directory_iterator(folder, error)) {
    const std::string name = e.path().filename().string();
    if (e.is_regular_file() && (EndsWith(name, ".db3") || EndsWith(name, ".mcap"))) files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end(), [](const std::string& a, const std::string& b) { return NaturalLess(a, b); });
  return files;
}

// A rosbag2 folder split into several files: their topics together, messages in file order.
class SplitBagReader final : public BagReader {
 public:
  explicit SplitBagReader(std::vector<std::unique_ptr<BagReader>> parts) : parts_(std::move(parts)) {
    std::map<std::string, BagTopic> topics;
    for (const auto& part : parts_) {
      for (const BagTopic& t : part->topics()) {
        BagTopic& merged = topics[t.name];
        merged.name = t.name;
        merged.type = t.type;
        merged.count += t.count;
      }
    }
    for (auto& [name, t] : topics) topics_.push_back(t);
  }
  const char* format_name() const override { return parts_.front()->format_name(); }
  absl::StatusOr<std::vector<BagMessageRef>> List(const std::string& topic) const override {
    std::vector<BagMessageRef> all;
    for (uint32_t i = 0; i < parts_.size(); ++i) {
      auto refs = parts_[i]->List(topic);
      if (!refs.ok()) return refs.status();
      for (BagMessageRef& r : *refs) {
        r.file = i;
        all.push_back(r);
      }
    }
    return all;
  }
  absl::StatusOr<ros::Message> Read(const BagTopic& topic, const BagMessageRef& ref) const override {
    if (ref.file >= parts_.size()) return absl::InvalidArgumentError("no such file in the bag");
    return parts_[ref.file]->Read(topic, ref);
  }

 private:
  std::vector<std::unique_ptr<BagReader>> parts_;
};

}  // namespace

bool BagReader::LooksLikeBag(const std::string& path) {
  const fs::path p(path);
  if (fs::is_regular_file(p)) return IsBagFileName(p.filename().string());
  if (!fs::is_directory(p)) return false;
  if (fs::exists(p / "metadata.yaml")) return true;
  std::error_code error;
  for (const fs::directory_entry& e : fs::directory_iterator(p, error)) {
    const std::string name = e.path().filename().string();
    if (e.is_regular_file() && (EndsWith(name, ".db3") || EndsWith(name, ".mcap"))) return true;
  }
  return false;
}

absl::StatusOr<std::unique_ptr<BagReader>> BagReader::Open(const std::string& path) {
  if (!fs::is_directory(path)) {
    if (!fs::exists(path)) return absl::NotFoundError(absl::StrCat(path, ": no such file or folder"));
    return OpenFile(path);
  }
  const std::vector<std::string> files = FilesOfFolder(path);
  if (files.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": a rosbag2 folder needs .db3 or .mcap files (none listed in metadata.yaml or found)"));
  }
  std::vector<std::unique_ptr<BagReader>> parts;
  for (const std::string& f : files) {
    auto part = OpenFile(f);
    if (!part.ok()) return part.status();
    parts.push_back(std::move(*part));
  }
  if (parts.size() == 1) return std::move(parts.front());
  return std::unique_ptr<BagReader>(new SplitBagReader(std::move(parts)));
}

const BagTopic* BagReader::FindTopic(const std::string& name) const {
  for (const BagTopic& t : topics_) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

std::string BagReader::DescribeTopics() const {
  if (topics_.empty()) return "no topics";
  std::vector<std::string> parts;
  for (const BagTopic& t : topics_) parts.push_back(absl::StrCat(t.name, " (", t.type, ", ", t.count, ")"));
  return absl::StrJoin(parts, ", ");
}

}  // namespace tether::io
