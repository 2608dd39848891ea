#include "common/io/zstd_codec.h"

#include <zstd.h>

#include "absl/strings/str_cat.h"

namespace tether::io {

absl::StatusOr<std::string> ZstdCompress(std::string_view raw, int level) {
  std::string packed(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress(packed.data(), packed.size(), raw.data(), raw.size(), level);
  if (ZSTD_isError(n)) return absl::InternalError(absl::StrCat("zstd: ", ZSTD_getErrorName(n)));
  packed.resize(n);
  return packed;
}

absl::StatusOr<std::string> ZstdDecompress(std::string_view packed, size_t expected_bytes) {
  const unsigned long long size = ZSTD_getFrameContentSize(packed.data(), packed.size());
  if (size == ZSTD_CONTENTSIZE_ERROR || size == ZSTD_CONTENTSIZE_UNKNOWN) {
    return absl::InvalidArgumentError("not a zstd frame with its content size");
  }
  if (size != expected_bytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("zstd content is ", size, " bytes where ", expected_bytes, " are expected"));
  }
  std::string raw(expected_bytes, '\0');
  const size_t got = ZSTD_decompress(raw.data(), raw.size(), packed.data(), packed.size());
  if (ZSTD_isError(got) || got != expected_bytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("zstd: ", ZSTD_isError(got) ? ZSTD_getErrorName(got) : "short frame"));
  }
  return raw;
}

}  // namespace tether::io
