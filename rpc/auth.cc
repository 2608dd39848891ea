#include "rpc/auth.h"
#include "rpc/wire.h"

#include <cmath>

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

int64_t RateLimiter::Admit(const std::string& client) {
  const auto now = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(mutex_);
  if (buckets_.size() > 10000) {
    // Forget clients whose bucket has refilled: they would start full anyway.
    for (auto it = buckets_.begin(); it != buckets_.end();) {
      const double idle = std::chrono::duration<double>(now - it->second.refilled).count();
      it = it->second.tokens + idle * per_second_ >= burst_ ? buckets_.erase(it) : std::next(it);
    }
  }
  auto [it, fresh] = buckets_.try_emplace(client, Bucket{burst_, now});
  Bucket& b = it->second;
  if (!fresh) {
    b.tokens = std::min(burst_, b.tokens + std::chrono::duration<double>(now - b.refilled).count() * per_second_);
    b.refilled = now;
  }
  if (b.tokens >= 1.0) {
    b.tokens -= 1.0;
    return 0;
  }
  return std::max<int64_t>(1, static_cast<int64_t>(std::ceil((1.0 - b.tokens) / per_second_ * 1000.0)));
}

absl::Status Authorizer::AdmitRate(grpc::ServerContextBase& context, const std::string& identity) const {
  if (!limiter_) return absl::OkStatus();
  // Without a policy the client is its address (the host: each connection has its own port).
  std::string client = identity;
  if (client.empty()) {
    client = context.peer();
    if (const size_t colon = client.rfind(':'); colon != std::string::npos && colon > client.find(':')) {
      client.resize(colon);
    }
  }
  const int64_t wait_ms = limiter_->Admit(client);
  if (wait_ms == 0) return absl::OkStatus();
  context.AddTrailingMetadata("retry-after-ms", std::to_string(wait_ms));
  return absl::ResourceExhaustedError(absl::StrCat("rate limit: retry after ", wait_ms, " ms"));
}

absl::Status Authorizer::Check(grpc::ServerContextBase& context, const std::string& map, auth::Role role) const {
  auto identity = Identify(context);
  if (!identity.ok()) return identity.status();
  if (policy_ && !policy_->Allows(*identity, map, role)) {
    return absl::PermissionDeniedError(
        absl::StrCat("'", *identity, "' may not ", std::string(auth::RoleName(role)), " map '", map, "'"));
  }
  if (auto elsewhere = routing::CheckMapShard(shard_, map); !elsewhere.ok()) return elsewhere;
  return AdmitRate(context, *identity);
}

absl::Status Authorizer::CheckCaller(grpc::ServerContextBase& context) const {
  auto identity = Identify(context);
  if (!identity.ok()) return identity.status();
  return AdmitRate(context, *identity);
}

bool Authorizer::MayRead(const std::string& identity, const std::string& map) const {
  return !policy_ || policy_->Allows(identity, map, auth::Role::kRead);
}

grpc::ServerUnaryReactor* RefuseUnlessAllowed(const Authorizer& authorizer, grpc::CallbackServerContext* context,
                                              const std::string& map, auth::Role role) {
  const absl::Status denied = authorizer.Check(*context, map, role);
  if (denied.ok()) return nullptr;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(denied));
  return reactor;
}

}  // namespace tether::wire
