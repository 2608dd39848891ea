#pragma once
// Who may do what to which map. A policy file (JSON) names the bearer tokens the services
// accept and what each identity may do:
//   {"tokens": [{"identity": "robot-a", "token": "..."}],
//    "grants": [{"identity": "robot-a", "maps": "fleet-*", "role": "write"},
//               {"identity": "cert:ops.example.org", "maps": "*", "role": "admin"}]}
// An identity is a token's name, or "cert:" and the subject a verified client certificate
// names (its first DNS SAN, else its common name). `maps` is a shell pattern (fnmatch).
// Roles nest: read < write < admin. Whatever no grant allows is denied. No gRPC here.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"

namespace tether::auth {

enum class Role : int { kRead = 1, kWrite = 2, kAdmin = 3 };
std::string_view RoleName(Role role);

class AccessPolicy {
 public:
  static absl::StatusOr<AccessPolicy> FromJson(std::string_view text);
  static absl::StatusOr<AccessPolicy> Load(const std::string& path);

  // The identity a bearer token stands for; compared in constant time per token.
  std::optional<std::string> IdentityOfToken(std::string_view token) const;
  bool Allows(const std::string& identity, const std::string& map, Role role) const;
  size_t token_count() const { return tokens_.size(); }

 private:
  struct Token {
    std::string identity, secret;
  };
  struct Grant {
    std::string identity, maps;
    Role role;
  };
  std::vector<Token> tokens_;
  std::vector<Grant> grants_;
};

}  // namespace tether::auth
