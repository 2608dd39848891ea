// MCAP files (the ROS 2 profile: ros2msg schemas, CDR messages). The layout, from the MCAP
// specification: the magic "\x89MCAP0\r\n", then records of an opcode byte, a uint64 length and
// the body, little-endian, until the magic again. Strings are a uint32 length and the bytes;
// a Chunk holds further records, compressed ("", "zstd" or "lz4" frames). The file is walked
// once: every Schema, Channel and Statistics record is kept, every Message is noted where it
// lies (its chunk and its offset in the chunk's records), and read again from there later.

#include <algorithm>
#include <cstring>
#include <fstream>
#include <list>
#include <map>
#include <mutex>

#include <lz4frame.h>
#include <zstd.h>

#include "absl/strings/str_cat.h"
#include "common/io/bag_reader.h"
#include "common/io/cdr.h"

namespace tether::io {
namespace {

constexpr char kMagic[] = "\x89MCAP0\r\n";
constexpr size_t kMagicSize = 8;
enum Opcode : uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kStatistics = 0x0B,
  kDataEnd = 0x0F,
};
constexpr uint64_t kNotInChunk = ~0ull;
// Decompressed chunks kept for reading messages again in file order.
constexpr size_t kCachedChunks = 2;
// The largest chunk read: recorders write chunks of a few MB (rosbag2's default 768 kB, MCAP's
// 4 MB); a larger claim is a damaged header.
constexpr uint64_t kMaxChunkBytes = uint64_t{1} << 30;

// Little-endian fields of one record body; a read past the end marks it failed.
class Fields {
 public:
  Fields(const uint8_t* data, size_t size) : data_(data), size_(size) {}
  bool ok() const { return ok_; }
  size_t position() const { return position_; }
  template <typename T>
  T Get() {
    T value{};
    if (!Have(sizeof(T))) return value;
    std::memcpy(&value, data_ + position_, sizeof(T));  // the machine is little-endian, as MCAP
    position_ += sizeof(T);
    return value;
  }
  std::string String() {
    const uint32_t n = Get<uint32_t>();
    if (!Have(n)) return {};
    std::string s(reinterpret_cast<const char*>(data_ + position_), n);
    position_ += n;
    return s;
  }
  void Skip(uint64_t n) {
    if (Have(n)) position_ += n;
  }
  bool Have(uint64_t n) {
    if (!ok_ || n > size_ - position_) ok_ = false;
    return ok_;
  }
  const uint8_t* here() const { return data_ + position_; }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t position_ = 0;
  bool ok_ = true;
};

absl::StatusOr<std::vector<uint8_t>> Decompress(const std::string& compression, const uint8_t* data, size_t size,
                                                uint64_t uncompressed_size) {
  // The header's size is checked against the compressed frame's own before anything is
  // allocated for it: a damaged header must not ask for gigabytes.
  if (uncompressed_size > kMaxChunkBytes) {
    return absl::DataLossError(absl::StrCat("chunk claims ", uncompressed_size, " bytes, beyond the ", kMaxChunkBytes, " read"));
  }
  if (compression.empty() && uncompressed_size != size) {
    return absl::DataLossError(absl::StrCat("uncompressed chunk of ", size, " bytes claims ", uncompressed_size));
  }
  if (compression == "zstd") {
    const unsigned long long framed = ZSTD_getFrameContentSize(data, size);
    if (framed == ZSTD_CONTENTSIZE_ERROR) return absl::DataLossError("zstd chunk: not a zstd frame");
    if (framed != ZSTD_CONTENTSIZE_UNKNOWN && framed != uncompressed_size) {
      return absl::DataLossError(absl::StrCat("zstd chunk holds ", framed, " bytes, its header says ", uncompressed_size));
    }
  }
  std::vector<uint8_t> out;
  if (compression.empty()) {
    out.assign(data, data + size);
  } else if (compression == "zstd") {
    out.resize(uncompressed_size);
    const size_t n = ZSTD_decompress(out.data(), out.size(), data, size);
    if (ZSTD_isError(n)) return absl::DataLossError(absl::StrCat("zstd chunk: ", ZSTD_getErrorName(n)));
    out.resize(n);
  } else if (compression == "lz4") {
    out.resize(uncompressed_size);
    LZ4F_dctx* context = nullptr;
    if (LZ4F_isError(LZ4F_createDecompressionContext(&context, LZ4F_VERSION))) {
      return absl::ResourceExhaustedError("lz4: no decompression context");
    }
    size_t written = 0, read = 0;
    size_t status = 1;
    while (status != 0 && read < size) {
      size_t out_room = out.size() - written, in_left = size - read;
      status = LZ4F_decompress(context, out.data() + written, &out_room, data + read, &in_left, nullptr);
      if (LZ4F_isError(status)) {
        LZ4F_freeDecompressionContext(context);
        return absl::DataLossError(absl::StrCat("lz4 chunk: ", LZ4F_getErrorName(status)));
      }
      written += out_room;
      read += in_left;
      if (out_room == 0 && in_left == 0) break;
    }
    LZ4F_freeDecompressionContext(context);
    out.resize(written);
  } else {
    return absl::UnimplementedError(absl::StrCat("chunk compression '", compression, "' is not read (none, zstd, lz4 are)"));
  }
  if (out.size() != uncompressed_size) {
    return absl::DataLossError(absl::StrCat("chunk holds ", out.size(), " bytes, its header says ", uncompressed_size));
  }
  return out;
}

class McapReader final : public BagReader {
 public:
  static absl::StatusOr<std::unique_ptr<BagReader>> Open(const std::string& path) {
    std::unique_ptr<McapReader> reader(new McapReader(path));
    if (auto s = reader->Index(); !s.ok()) return absl::Status(s.code(), absl::StrCat(path, ": ", s.message()));
    return reader;
  }

  const char* format_name() const override { return "MCAP"; }

  absl::StatusOr<std::vector<BagMessageRef>> List(const std::string& topic) const override {
    auto it = messages_.find(topic);
    if (it == messages_.end()) return std::vector<BagMessageRef>();
    std::vector<BagMessageRef> refs = it->second;
    std::stable_sort(refs.begin(), refs.end(),
                     [](const BagMessageRef& a, const BagMessageRef& b) { return a.log_ns < b.log_ns; });
    return refs;
  }

  absl::StatusOr<ros::Message> Read(const BagTopic& topic, const BagMessageRef& ref) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<uint8_t> record;
    const uint8_t* body = nullptr;
    uint64_t body_size = 0;
    if (ref.place == kNotInChunk) {
      auto read = ReadRecordAt(ref.offset);
      if (!read.ok()) return read.status();
      record = std::move(read->second);
      body = record.data();
      body_size = record.size();
    } else {
      auto chunk = ChunkRecords(ref.place);
      if (!chunk.ok()) return chunk.status();
      Fields inner((*chunk)->data(), (*chunk)->size());
      inner.Skip(ref.offset);
      inner.Get<uint8_t>();
      body_size = inner.Get<uint64_t>();
      if (!inner.Have(body_size)) return absl::DataLossError(topic.name + ": message lies beyond its chunk");
      body = inner.here();
    }
    Fields message(body, body_size);
    message.Skip(2 + 4 + 8 + 8);  // channel id, sequence, log time, publish time
    if (!message.ok()) return absl::DataLossError(topic.name + ": message record too short");
    return ros::DecodeCdr(topic.type, message.here(), body_size - message.position());
  }

 private:
  explicit McapReader(std::string path) : path_(std::move(path)) {}

  struct Channel {
    std::string topic;
    std::string type;
    std::string encoding;
  };

  // The record at `offset`: its opcode and body.
  absl::StatusOr<std::pair<uint8_t, std::vector<uint8_t>>> ReadRecordAt(uint64_t offset) const {
    file_.clear();
    file_.seekg(static_cast<std::streamoff>(offset));
    uint8_t opcode = 0;
    uint64_t length = 0;
    if (!file_.read(reinterpret_cast<char*>(&opcode), 1) || !file_.read(reinterpret_cast<char*>(&length), 8)) {
      return absl::DataLossError(absl::StrCat("truncated record at byte ", offset));
    }
    if (length > file_size_ - offset - 9) return absl::DataLossError(absl::StrCat("record at byte ", offset, " runs past the end"));
    std::vector<uint8_t> body(length);
    if (!file_.read(reinterpret_cast<char*>(body.data()), static_cast<std::streamsize>(length))) {
      return absl::DataLossError(absl::StrCat("truncated record at byte ", offset));
    }
    return std::make_pair(opcode, std::move(body));
  }

  // The records inside the chunk at `offset`, decompressed (the last few kept).
  absl::StatusOr<const std::vector<uint8_t>*> ChunkRecords(uint64_t offset) const {
    for (auto it = chunks_.begin(); it != chunks_.end(); ++it) {
      if (it->first == offset) {
        chunks_.splice(chunks_.begin(), chunks_, it);
        return &chunks_.front().second;
      }
    }
    auto record = ReadRecordAt(offset);
    if (!record.ok()) return record.status();
    Fields chunk(record->second.data(), record->second.size());
    chunk.Skip(8 + 8);  // message start and end times
    const uint64_t uncompressed_size = chunk.Get<uint64_t>();
    chunk.Get<uint32_t>();  // CRC of the uncompressed records; 0 when not computed
    const std::string compression = chunk.String();
    const uint64_t compressed_size = chunk.Get<uint64_t>();
    if (!chunk.Have(compressed_size)) return absl::DataLossError(absl::StrCat("chunk at byte ", offset, " is truncated"));
    auto records = Decompress(compression, chunk.here(), compressed_size, uncompressed_size);
    if (!records.ok()) return absl::Status(records.status().code(), absl::StrCat("chunk at byte ", offset, ": ", records.status().message()));
    chunks_.emplace_front(offset, std::move(*records));
    while (chunks_.size() > kCachedChunks) chunks_.pop_back();
    return &chunks_.front().second;
  }

  // The records of `data` (the file's data section or a chunk's contents).
  absl::Status Walk(const uint8_t* data, size_t size, uint64_t chunk_offset, uint64_t file_offset) {
    Fields records(data, size);
    while (records.position() < size) {
      const size_t start = records.position();
      const uint8_t opcode = records.Get<uint8_t>();
      const uint64_t length = records.Get<uint64_t>();
      if (!records.Have(length)) return absl::DataLossError(absl::StrCat("record at byte ", file_offset + start, " runs past the end"));
      Fields body(records.here(), length);
      switch (opcode) {
        case kSchema: {
          const uint16_t id = body.Get<uint16_t>();
          schemas_[id] = body.String();
          break;
        }
        case kChannel: {
          const uint16_t id = body.Get<uint16_t>();
          const uint16_t schema = body.Get<uint16_t>();
          Channel c;
          c.topic = body.String();
          c.encoding = body.String();
          auto s = schemas_.find(schema);
          c.type = s == schemas_.end() ? "" : s->second;
          channels_[id] = std::move(c);
          break;
        }
        case kMessage: {
          const uint16_t channel = body.Get<uint16_t>();
          body.Get<uint32_t>();
          const uint64_t log_time = body.Get<uint64_t>();
          auto c = channels_.find(channel);
          if (!body.ok() || c == channels_.end()) {
            return absl::DataLossError(absl::StrCat("message at byte ", file_offset + start, " names no known channel"));
          }
          BagMessageRef ref;
          ref.log_ns = static_cast<int64_t>(log_time);
          ref.place = chunk_offset;
          ref.offset = chunk_offset == kNotInChunk ? file_offset + start : start;
          messages_[c->second.topic].push_back(ref);
          break;
        }
        case kChunk: {
          if (chunk_offset != kNotInChunk) return absl::DataLossError("a chunk inside a chunk");
          const uint64_t offset = file_offset + start;
          auto inner = ChunkRecords(offset);
          if (!inner.ok()) return inner.status();
          const std::vector<uint8_t> contents = **inner;  // a copy: walking may evict it
          if (auto s = Walk(contents.data(), contents.size(), offset, 0); !s.ok()) return s;
          break;
        }
        case kStatistics: {
          body.Skip(8 + 2 + 4 + 4 + 4 + 4 + 8 + 8);
          const uint32_t bytes = body.Get<uint32_t>();
          for (uint32_t read = 0; read + 10 <= bytes && body.ok(); read += 10) {
            const uint16_t channel = body.Get<uint16_t>();
            statistics_[channel] = body.Get<uint64_t>();
          }
          break;
        }
        default:
          break;  // headers, indexes, attachments, metadata: not needed to read messages
      }
      if (!body.ok()) return absl::DataLossError(absl::StrCat("record at byte ", file_offset + start, " is malformed"));
      records.Skip(length);
    }
    return absl::OkStatus();
  }

  absl::Status Index() {
    file_.open(path_, std::ios::binary);
    if (!file_) return absl::NotFoundError("cannot open");
    file_.seekg(0, std::ios::end);
    file_size_ = static_cast<uint64_t>(file_.tellg());
    char magic[kMagicSize];
    file_.seekg(0);
    if (file_size_ < 2 * kMagicSize || !file_.read(magic, kMagicSize) || std::memcmp(magic, kMagic, kMagicSize) != 0) {
      return absl::InvalidArgumentError("not an MCAP file (no magic)");
    }
    file_.seekg(static_cast<std::streamoff>(file_size_ - kMagicSize));
    if (!file_.read(magic, kMagicSize) || std::memcmp(magic, kMagic, kMagicSize) != 0) {
      return absl::DataLossError("truncated: the file ends without MCAP's closing magic (was the recording cut short?)");
    }
    // The data and summary sections record by record, chunks as they come.
    uint64_t offset = kMagicSize;
    while (offset + 9 <= file_size_ - kMagicSize) {
      auto record = ReadRecordAt(offset);
      if (!record.ok()) return record.status();
      const uint64_t length = record->second.size();
      if (record->first == kFooter) break;
      if (record->first != kDataEnd) {
        // Walked as a one-record section (a chunk decompresses and notes its messages there).
        std::vector<uint8_t> framed(9 + length);
        framed[0] = record->first;
        std::memcpy(framed.data() + 1, &length, 8);
        std::copy(record->second.begin(), record->second.end(), framed.begin() + 9);
        if (auto s = Walk(framed.data(), framed.size(), kNotInChunk, offset); !s.ok()) return s;
      }
      offset += 9 + length;
    }
    std::map<std::string, BagTopic> topics;
    for (const auto& [id, c] : channels_) {
      BagTopic& t = topics[c.topic];
      t.name = c.topic;
      if (c.encoding != "cdr") {
        t.type = absl::StrCat(c.type, " (", c.encoding, ")");
      } else {
        t.type = c.type;
      }
    }
    for (auto& [name, t] : topics) {
      uint64_t indexed = 0;
      bool have_statistics = !statistics_.empty();
      for (const auto& [id, c] : channels_) {
        if (c.topic != name) continue;
        auto s = statistics_.find(id);
        indexed += s == statistics_.end() ? 0 : s->second;
      }
      auto m = messages_.find(name);
      t.count = have_statistics ? indexed : (m == messages_.end() ? 0 : m->second.size());
      topics_.push_back(t);
    }
    return absl::OkStatus();
  }

  std::string path_;
  mutable std::ifstream file_;
  uint64_t file_size_ = 0;
  std::map<uint16_t, std::string> schemas_;
  std::map<uint16_t, Channel> channels_;
  std::map<uint16_t, uint64_t> statistics_;
  std::map<std::string, std::vector<BagMessageRef>> messages_;
  mutable std::mutex mutex_;
  mutable std::list<std::pair<uint64_t, std::vector<uint8_t>>> chunks_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenMcap(const std::string& path) { return McapReader::Open(path); }

}  // namespace tether::io
