#include "frontend/service/frontend_service.h"

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <thread>

#include "absl/strings/str_cat.h"
#include "rpc/wire.h"

namespace tether::frontend {
namespace {

// A loop candidate's record as the API gives it (scan replies and GetLoopClosures).
void LoopClosureToProto(const LoopRecord& c, v1::LoopClosure* l) {
  l->set_from_node_id(c.from_id);
  l->set_to_node_id(c.to_id);
  l->set_distance_m(c.distance_m);
  l->set_view_overlap(c.view_overlap);
  l->set_verified(c.verified);
  l->set_reason(c.reason);
  l->set_registered_overlap(c.registered_overlap);
  l->set_rmse_m(c.rmse_m);
  if (c.surface_agreement >= 0.0) l->set_surface_agreement(c.surface_agreement);
  l->set_edge_id(c.edge_id);
}

}  // namespace

void EncodeReply(const ScanReply& reply, v1::ScanResult* out) {
  const ScanRecord& s = reply.record;
  out->set_map(s.map);
  out->set_trajectory(s.trajectory);
  out->set_scan_id(s.scan_id);
  out->set_already_processed(reply.already_processed);
  wire::ToProto(s.T_map_base, out->mutable_t_map_base());
  out->set_keyframe_node_id(s.keyframe_id);
  wire::ToProto(s.T_keyframe_base, out->mutable_t_keyframe_base());
  out->set_new_keyframe(s.new_keyframe);
  for (const LoopRecord& c : reply.loop_candidates) LoopClosureToProto(c, out->add_loop_closures());
  if (!s.quality.has_registration) return;
  const ScanQuality& q = s.quality;
  v1::RegistrationQuality* r = out->mutable_registration();
  r->set_converged(q.converged);
  r->set_iterations(static_cast<uint32_t>(q.iterations));
  r->set_inlier_ratio(q.inlier_ratio);
  r->set_overlap(q.overlap);
  r->set_rmse_m(q.rmse_m);
  r->set_alignability(q.alignability);
  r->set_degenerate(q.degenerate);
  for (int i = 0; i < 3; ++i) r->add_degenerate_direction(q.degenerate_direction[i]);
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) r->mutable_information()->add_values(q.information(i, j));
  }
  r->set_accepted(q.accepted);
  r->set_seconds(q.seconds);
}

namespace {

// One StreamScans call. Reads run ahead of processing by at most `max_in_flight` scans (the
// stream's backpressure); results are written as the workers finish them. The call finishes
// once reading has ended (or an error ended it), nothing is in flight and every result is
// written.
class ScanStreamReactor final : public grpc::ServerBidiReactor<v1::Scan, v1::ScanResult> {
 public:
  ScanStreamReactor(FrontendEngine* engine, size_t max_points, size_t max_in_flight,
                    const wire::Authorizer* authorizer, grpc::CallbackServerContext* context)
      : engine_(engine), max_points_(max_points), max_in_flight_(max_in_flight), authorizer_(authorizer),
        context_(context) {
    reading_ = true;
    StartRead(&incoming_);
  }

  void OnReadDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mutex_);
    reading_ = false;
    if (!ok || !error_.ok()) {
      reads_done_ = true;
      MaybeFinishLocked();
      return;
    }
    // Each scan names its map: each is authorised (an error ends the stream, as a bad scan does).
    if (auto denied = authorizer_->Check(*context_, incoming_.map(), auth::Role::kWrite); !denied.ok()) {
      error_ = denied;
      reads_done_ = true;
      MaybeFinishLocked();
      return;
    }
    absl::StatusOr<ScanRequest> request =
        DecodeScan(incoming_, max_points_, engine_->options().loops);
    if (!request.ok()) {
      error_ = request.status();
      reads_done_ = true;
      MaybeFinishLocked();
      return;
    }
    ++in_flight_;
    // Submitted under the lock: a completion may start the next read meanwhile, and that scan
    // must not reach the engine before this one. (Submit only queues; the completion runs
    // later, on a worker, and takes this lock then.)
    engine_->Submit(std::move(*request),
                    [this](absl::StatusOr<ScanReply> reply) { OnProcessed(std::move(reply)); });
    ReadMoreLocked();
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mutex_);
    writing_ = false;
    outgoing_.pop_front();
    if (!ok) {
      // The client is gone: drop what is left to write; processing still completes and is
      // stored, so a resent scan gets its result.
      outgoing_.clear();
      client_gone_ = true;
      if (error_.ok()) error_ = absl::CancelledError("the client went away");
    }
    WriteNextLocked();
    MaybeFinishLocked();
  }

  void OnDone() override { delete this; }

 private:
  void OnProcessed(absl::StatusOr<ScanReply> reply) {
    std::lock_guard<std::mutex> lock(mutex_);
    --in_flight_;
    if (!reply.ok()) {
      if (error_.ok()) error_ = reply.status();
      if (!reading_) reads_done_ = true;
    } else if (!client_gone_) {
      // Also after an error: the scans before it were accepted and get their results.
      outgoing_.emplace_back();
      EncodeReply(*reply, &outgoing_.back());
      WriteNextLocked();
    }
    ReadMoreLocked();
    MaybeFinishLocked();
  }

  void ReadMoreLocked() {
    if (reading_ || reads_done_ || !error_.ok() || in_flight_ >= max_in_flight_) return;
    reading_ = true;
    StartRead(&incoming_);
  }

  void WriteNextLocked() {
    if (writing_ || outgoing_.empty()) return;
    writing_ = true;
    StartWrite(&outgoing_.front());
  }

  void MaybeFinishLocked() {
    // Reading must have ended, unless an error ends the call: a read still pending then (the
    // client's next scan, or its half-close) is not waited for, so that a client waiting for
    // this scan's answer hears the error; the read completes with ok = false.
    const bool reading_over = error_.ok() ? reads_done_ && !reading_ : true;
    if (finished_ || !reading_over || in_flight_ > 0 || writing_ || !outgoing_.empty()) {
      return;
    }
    finished_ = true;
    Finish(wire::ToGrpcStatus(error_));
  }

  FrontendEngine* engine_;
  size_t max_points_;
  size_t max_in_flight_;
  const wire::Authorizer* authorizer_;
  grpc::CallbackServerContext* context_;
  std::mutex mutex_;
  v1::Scan incoming_;
  std::deque<v1::ScanResult> outgoing_;  // front() is being written while writing_
  size_t in_flight_ = 0;
  bool reading_ = false;
  bool reads_done_ = false;
  bool writing_ = false;
  bool finished_ = false;
  bool client_gone_ = false;
  absl::Status error_;
};

}  // namespace

FrontendService::FrontendService(FrontendEngine* engine, size_t max_points,
                                 size_t max_in_flight_per_stream, const wire::Authorizer* authorizer)
    : engine_(engine),
      max_points_(max_points),
      max_in_flight_per_stream_(max_in_flight_per_stream),
      authorizer_(authorizer ? authorizer : &open_) {}

FrontendService::~FrontendService() {
  std::unique_lock<std::mutex> lock(blocking_mutex_);
  blocking_done_.wait(lock, [this] { return blocking_calls_ == 0; });
}

grpc::ServerUnaryReactor* FrontendService::SubmitScan(grpc::CallbackServerContext* context,
                                                      const v1::Scan* request,
                                                      v1::ScanResult* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<ScanRequest> scan = DecodeScan(*request, max_points_, engine_->options().loops);
  if (!scan.ok()) {
    reactor->Finish(wire::ToGrpcStatus(scan.status()));
    return reactor;
  }
  engine_->Submit(std::move(*scan), [reactor, response](absl::StatusOr<ScanReply> reply) {
    if (reply.ok()) EncodeReply(*reply, response);
    reactor->Finish(wire::ToGrpcStatus(reply.status()));
  });
  return reactor;
}

grpc::ServerBidiReactor<v1::Scan, v1::ScanResult>* FrontendService::StreamScans(
    grpc::CallbackServerContext* context) {
  return new ScanStreamReactor(engine_, max_points_, max_in_flight_per_stream_, authorizer_, context);
}

void FrontendService::RunBlocking(grpc::ServerUnaryReactor* reactor,
                                  std::function<absl::Status()> body) {
  RunDetached([reactor, body = std::move(body)] { reactor->Finish(wire::ToGrpcStatus(body())); });
}

void FrontendService::RunDetached(std::function<void()> body) {
  {
    std::lock_guard<std::mutex> lock(blocking_mutex_);
    ++blocking_calls_;
  }
  std::thread([this, body = std::move(body)] {
    body();
    std::lock_guard<std::mutex> lock(blocking_mutex_);
    --blocking_calls_;
    blocking_done_.notify_all();
  }).detach();
}

namespace {

// Server-streaming export: a thread walks the engine's scans and writes them one at a time,
// each write awaited before the next scan is read, so a call buffers one scan at most and a
// slow reader slows only its own call. The thread calls Finish last and touches nothing of the
// reactor after it (OnDone deletes it).
class ExportScansReactor final : public grpc::ServerWriteReactor<v1::ExportedScan> {
 public:
  absl::Status Write(const ExportedScan& e, bool compress) {
    message_.Clear();
    message_.set_trajectory(e.trajectory);
    message_.set_scan_id(e.scan_id);
    message_.set_stamp_ns(e.stamp_ns);
    message_.set_keyframe(e.keyframe);
    wire::ToProto(e.T_map_base, message_.mutable_t_map_base());
    message_.set_optimized(e.optimized);
    wire::ToProto(e.T_base_sensor, message_.mutable_t_base_sensor());
    message_.set_planar(e.planar);
    message_.set_revision(e.revision);
    message_.set_downsampled(e.downsampled);
    if (auto s = wire::PackPointCloud(e.points_sensor, {}, compress, message_.mutable_points()); !s.ok()) {
      return s;
    }
    std::unique_lock<std::mutex> lock(mutex_);
    writing_ = true;
    lock.unlock();
    StartWrite(&message_);
    lock.lock();
    written_.wait(lock, [this] { return !writing_; });
    return write_ok_ ? absl::OkStatus() : absl::CancelledError("the client went away");
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mutex_);
    write_ok_ = ok;
    writing_ = false;
    written_.notify_all();
  }
  void OnDone() override { delete this; }

 private:
  v1::ExportedScan message_;
  std::mutex mutex_;
  std::condition_variable written_;
  bool writing_ = false, write_ok_ = true;
};

}  // namespace

grpc::ServerWriteReactor<v1::ExportedScan>* FrontendService::ExportScans(
    grpc::CallbackServerContext* context, const v1::ExportScansRequest* request) {
  auto* reactor = new ExportScansReactor();
  if (auto denied = authorizer_->Check(*context, request->map(), auth::Role::kRead); !denied.ok()) {
    reactor->Finish(wire::ToGrpcStatus(denied));
    return reactor;
  }
  if (auto s = graph::ValidateMapName(request->map()); !s.ok()) {
    reactor->Finish(wire::ToGrpcStatus(s));
    return reactor;
  }
  if (request->selection() != v1::SCAN_SELECTION_UNSPECIFIED &&
      request->selection() != v1::SCAN_SELECTION_KEYFRAMES && request->selection() != v1::SCAN_SELECTION_ALL) {
    reactor->Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                 absl::StrCat("unknown scan selection ", request->selection())));
    return reactor;
  }
  RunDetached([this, reactor, request] {
    const bool compress = request->compress();
    const absl::Status status = engine_->ExportScans(
        request->map(), request->trajectory(), request->selection() == v1::SCAN_SELECTION_ALL,
        [reactor, compress](const ExportedScan& e) { return reactor->Write(e, compress); });
    reactor->Finish(wire::ToGrpcStatus(status));
  });
  return reactor;
}

grpc::ServerUnaryReactor* FrontendService::Flush(grpc::CallbackServerContext* context,
                                                 const v1::FlushRequest* request,
                                                 v1::FlushResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  if (auto s = graph::ValidateMapName(request->map()); !s.ok()) {
    reactor->Finish(wire::ToGrpcStatus(s));
    return reactor;
  }
  const double timeout_s = request->timeout_s() > 0 ? request->timeout_s() : 30.0;
  RunBlocking(reactor, [this, request, response, timeout_s]() -> absl::Status {
    auto result = engine_->Flush(request->map(), timeout_s, request->optimize());
    if (!result.ok()) return result.status();
    response->set_nodes_delivered(result->nodes_delivered);
    response->set_edges_delivered(result->edges_delivered);
    if (result->optimization) {
      response->set_optimized(true);
      response->set_revision(result->optimization->revision);
      response->set_final_chi2(result->optimization->final_chi2);
      response->set_iterations(static_cast<uint32_t>(result->optimization->iterations));
      response->set_seconds(result->optimization->seconds);
      response->mutable_rejected_edge_ids()->Add(result->optimization->rejected_edge_ids.begin(),
                                                 result->optimization->rejected_edge_ids.end());
    }
    return absl::OkStatus();
  });
  return reactor;
}

grpc::ServerUnaryReactor* FrontendService::GetScanPoses(grpc::CallbackServerContext* context,
                                                        const v1::GetScanPosesRequest* request,
                                                        v1::GetScanPosesResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kRead)) return refused;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  RunBlocking(reactor, [this, request, response]() -> absl::Status {
    auto poses = engine_->GetScanPoses(request->map(), request->trajectory());
    if (!poses.ok()) return poses.status();
    response->set_revision(poses->revision);
    for (const ScanPoseEntry& e : poses->poses) {
      v1::ScanPose* p = response->add_poses();
      p->set_scan_id(e.scan_id);
      p->set_stamp_ns(e.stamp_ns);
      wire::ToProto(e.T_map_base, p->mutable_t_map_base());
      p->set_optimized(e.optimized);
    }
    return absl::OkStatus();
  });
  return reactor;
}

grpc::ServerUnaryReactor* FrontendService::GetLoopClosures(
    grpc::CallbackServerContext* context, const v1::GetLoopClosuresRequest* request,
    v1::GetLoopClosuresResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kRead)) return refused;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  RunBlocking(reactor, [this, request, response]() -> absl::Status {
    auto loops = engine_->GetLoopClosures(request->map(), request->trajectory());
    if (!loops.ok()) return loops.status();
    for (const LoopRecord& l : loops->candidates) {
      v1::LoopClosure* c = response->add_closures();
      c->set_trajectory(l.trajectory);
      LoopClosureToProto(l, c);
      const bool rejected = l.verified && loops->rejected_by_backend.count(l.edge_id) > 0;
      c->set_rejected_by_backend(rejected);
      response->set_candidates(response->candidates() + 1);
      response->set_verified(response->verified() + (l.verified ? 1 : 0));
      response->set_rejected_by_backend(response->rejected_by_backend() + (rejected ? 1 : 0));
    }
    return absl::OkStatus();
  });
  return reactor;
}

}  // namespace tether::frontend
