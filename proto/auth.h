#pragma once
// Identity and per-map authorisation of a gRPC call, for both services: the caller is the
// identity of its bearer token ("authorization: Bearer TOKEN" metadata) or, without one, of
// its verified client certificate ("cert:" + first DNS SAN, else the common name). With no
// policy configured every call is allowed (the services then listen without TLS, on loopback
// unless told otherwise); with one, a call without a known identity is UNAUTHENTICATED and
// one whose identity lacks the role on the map is PERMISSION_DENIED.

#include <memory>
#include <optional>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "common/auth/access_policy.h"

namespace tether::wire {

class Authorizer {
 public:
  Authorizer() = default;  // allows everything
  explicit Authorizer(auth::AccessPolicy policy) : policy_(std::move(policy)) {}
  bool enabled() const { return policy_.has_value(); }

  // The caller's identity; empty when the policy is off.
  absl::StatusOr<std::string> Identify(const grpc::ServerContextBase& context) const;
  absl::Status Check(const grpc::ServerContextBase& context, const std::string& map, auth::Role role) const;
  // For calls that list maps: whether `identity` may read `map`.
  bool MayRead(const std::string& identity, const std::string& map) const;

 private:
  std::optional<auth::AccessPolicy> policy_;
};

}  // namespace tether::wire
