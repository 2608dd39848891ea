#pragma once
// Identity and per-map authorisation of a gRPC call, for both services: the caller is the
// identity of its bearer token ("authorization: Bearer TOKEN" metadata) or, without one, of
// its verified client certificate ("cert:" + first DNS SAN, else the common name). With no
// policy configured every call is allowed (the services then listen without TLS, on loopback
// unless told otherwise); with one, a call without a known identity is UNAUTHENTICATED and
// one whose identity lacks the role on the map is PERMISSION_DENIED. An optional rate limit
// applies per client on top.

#include <algorithm>
#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "common/auth/access_policy.h"
#include "common/routing/map_shards.h"

namespace tether::wire {

// Calls per second each client may make: a token bucket per client (its identity, or its
// address without a policy), refilled at `per_second` up to `burst`. A call beyond it is
// RESOURCE_EXHAUSTED, with the wait in the message and in the trailer "retry-after-ms".
class RateLimiter {
 public:
  RateLimiter(double per_second, double burst) : per_second_(per_second), burst_(std::max(1.0, burst)) {}
  // 0 when admitted, else the milliseconds until a call would be.
  int64_t Admit(const std::string& client);

 private:
  struct Bucket {
    double tokens = 0;
    std::chrono::steady_clock::time_point refilled;
  };
  const double per_second_, burst_;
  std::mutex mutex_;
  std::unordered_map<std::string, Bucket> buckets_;
};

class Authorizer {
 public:
  Authorizer() = default;  // allows everything
  // `shard`: the maps this service holds when maps are spread over several (map_shards.h);
  // a call naming another map is FAILED_PRECONDITION, naming the shard to ask.
  explicit Authorizer(std::optional<auth::AccessPolicy> policy, std::shared_ptr<RateLimiter> limiter = nullptr,
                      routing::MapShard shard = {})
      : policy_(std::move(policy)), limiter_(std::move(limiter)), shard_(shard) {}
  bool enabled() const { return policy_.has_value(); }

  // The caller's identity; empty when the policy is off.
  absl::StatusOr<std::string> Identify(const grpc::ServerContextBase& context) const;
  // Identity, then permission, then the map's shard, then the caller's rate. `context` is not const: a refusal for
  // rate adds the retry hint to its trailers.
  absl::Status Check(grpc::ServerContextBase& context, const std::string& map, auth::Role role) const;
  // The same for calls that name no single map (the rate only, after the identity).
  absl::Status CheckCaller(grpc::ServerContextBase& context) const;
  // For calls that list maps: whether `identity` may read `map`.
  bool MayRead(const std::string& identity, const std::string& map) const;

 private:
  absl::Status AdmitRate(grpc::ServerContextBase& context, const std::string& identity) const;

  std::optional<auth::AccessPolicy> policy_;
  std::shared_ptr<RateLimiter> limiter_;
  routing::MapShard shard_;
};

// The preamble of a unary call on one map: nothing when the caller may act on `map` with
// `role`; else the call's reactor, finished with the refusal, for the handler to return:
//   if (auto* refused = RefuseUnlessAllowed(authorizer, context, request->map(), role)) return refused;
grpc::ServerUnaryReactor* RefuseUnlessAllowed(const Authorizer& authorizer, grpc::CallbackServerContext* context,
                                              const std::string& map, auth::Role role);

}  // namespace tether::wire
