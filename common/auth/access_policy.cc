#include "common/auth/access_policy.h"

#include <fnmatch.h>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "common/io/file_io.h"

namespace tether::auth {

std::string_view RoleName(Role role) {
  switch (role) {
    case Role::kRead: return "read";
    case Role::kWrite: return "write";
    case Role::kAdmin: return "admin";
  }
  return "unknown";
}

namespace {

bool SameSecret(std::string_view a, std::string_view b) {
  // Constant time in the secret's content (the length is not secret).
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

absl::StatusOr<AccessPolicy> AccessPolicy::FromJson(std::string_view text) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return absl::InvalidArgumentError("access policy: not a JSON object");
  AccessPolicy policy;
  const auto text_field = [](const nlohmann::json& o, const char* key, std::string* out) {
    if (!o.is_object() || !o.contains(key) || !o[key].is_string() || o[key].get<std::string>().empty()) return false;
    *out = o[key].get<std::string>();
    return true;
  };
  if (j.contains("tokens")) {
    if (!j["tokens"].is_array()) return absl::InvalidArgumentError("access policy: \"tokens\" must be a list");
    for (size_t i = 0; i < j["tokens"].size(); ++i) {
      Token t;
      if (!text_field(j["tokens"][i], "identity", &t.identity) || !text_field(j["tokens"][i], "token", &t.secret)) {
        return absl::InvalidArgumentError(absl::StrCat("access policy: token ", i, " needs an identity and a token"));
      }
      if (t.secret.size() < 16) {
        return absl::InvalidArgumentError(absl::StrCat("access policy: the token of '", t.identity,
                                                       "' is shorter than 16 characters"));
      }
      if (t.identity.rfind("cert:", 0) == 0) {
        return absl::InvalidArgumentError("access policy: \"cert:\" identities come from certificates, not tokens");
      }
      for (const Token& other : policy.tokens_) {
        if (other.secret == t.secret) return absl::InvalidArgumentError("access policy: two identities share a token");
      }
      policy.tokens_.push_back(std::move(t));
    }
  }
  if (!j.contains("grants") || !j["grants"].is_array()) {
    return absl::InvalidArgumentError("access policy: needs a \"grants\" list");
  }
  for (size_t i = 0; i < j["grants"].size(); ++i) {
    const nlohmann::json& g = j["grants"][i];
    Grant grant;
    std::string role;
    if (!text_field(g, "identity", &grant.identity) || !text_field(g, "maps", &grant.maps) ||
        !text_field(g, "role", &role)) {
      return absl::InvalidArgumentError(absl::StrCat("access policy: grant ", i, " needs identity, maps and role"));
    }
    if (role == "read") {
      grant.role = Role::kRead;
    } else if (role == "write") {
      grant.role = Role::kWrite;
    } else if (role == "admin") {
      grant.role = Role::kAdmin;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("access policy: grant ", i, ": role '", role, "' is not read, write or admin"));
    }
    policy.grants_.push_back(std::move(grant));
  }
  return policy;
}

absl::StatusOr<AccessPolicy> AccessPolicy::Load(const std::string& path) {
  auto text = io::ReadFile(path);
  if (!text.ok()) return text.status();
  auto policy = FromJson(*text);
  if (!policy.ok()) return absl::Status(policy.status().code(), absl::StrCat(path, ": ", policy.status().message()));
  return policy;
}

std::optional<std::string> AccessPolicy::IdentityOfToken(std::string_view token) const {
  std::optional<std::string> found;
  for (const Token& t : tokens_) {
    if (SameSecret(t.secret, token)) found = t.identity;  // no early exit
  }
  return found;
}

bool AccessPolicy::Allows(const std::string& identity, const std::string& map, Role role) const {
  for (const Grant& g : grants_) {
    if (g.identity != identity || static_cast<int>(g.role) < static_cast<int>(role)) continue;
    if (fnmatch(g.maps.c_str(), map.c_str(), 0) == 0) return true;
  }
  return false;
}

}  // namespace tether::auth
