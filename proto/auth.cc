#include "proto/auth.h"

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace tether::wire {

namespace {

std::optional<std::string> CertificateIdentity(const grpc::ServerContextBase& context) {
  const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (!auth || !auth->IsPeerAuthenticated()) return std::nullopt;
  for (const char* property : {"x509_subject_alternative_name", "x509_common_name"}) {
    for (const grpc::string_ref& value : auth->FindPropertyValues(property)) {
      if (value.size() > 0) return absl::StrCat("cert:", std::string(value.data(), value.size()));
    }
  }
  return std::nullopt;
}

}  // namespace

absl::StatusOr<std::string> Authorizer::Identify(const grpc::ServerContextBase& context) const {
  if (!policy_) return std::string();
  const auto& metadata = context.client_metadata();
  auto it = metadata.find("authorization");
  if (it != metadata.end()) {
    const std::string value(it->second.data(), it->second.size());
    if (!absl::StartsWithIgnoreCase(value, "bearer ")) {
      return absl::UnauthenticatedError("the authorization header is not a bearer token");
    }
    if (auto identity = policy_->IdentityOfToken(value.substr(7))) return *identity;
    return absl::UnauthenticatedError("unknown bearer token");
  }
  if (auto identity = CertificateIdentity(context)) return *identity;
  return absl::UnauthenticatedError("no credentials: send a bearer token or a client certificate");
}

absl::Status Authorizer::Check(const grpc::ServerContextBase& context, const std::string& map, auth::Role role) const {
  if (!policy_) return absl::OkStatus();
  auto identity = Identify(context);
  if (!identity.ok()) return identity.status();
  if (policy_->Allows(*identity, map, role)) return absl::OkStatus();
  return absl::PermissionDeniedError(
      absl::StrCat("'", *identity, "' may not ", std::string(auth::RoleName(role)), " map '", map, "'"));
}

bool Authorizer::MayRead(const std::string& identity, const std::string& map) const {
  return !policy_ || policy_->Allows(identity, map, auth::Role::kRead);
}

}  // namespace tether::wire
