#include "server/service/pose_graph_service.h"

#include <algorithm>
#include <deque>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "server/service/proto_convert.h"

namespace tether::service {
namespace {

grpc::ServerUnaryReactor* Finish(grpc::CallbackServerContext* context, const absl::Status& s) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(s));
  return reactor;
}

// Wire nodes or edges as the core's; the first that does not convert is the error.
template <typename Message, typename Core>
absl::Status ConvertEach(const google::protobuf::RepeatedPtrField<Message>& in, std::vector<Core>* out) {
  out->reserve(static_cast<size_t>(in.size()));
  for (const Message& m : in) {
    auto converted = wire::FromProto(m);
    if (!converted.ok()) return converted.status();
    out->push_back(std::move(*converted));
  }
  return absl::OkStatus();
}

absl::Status CheckWriteSize(size_t items, size_t limit) {
  if (items <= limit) return absl::OkStatus();
  return absl::ResourceExhaustedError(
      absl::StrCat("the write holds ", items, " nodes, edges or ids; the server takes at most ", limit,
                   " at a time: split it"));
}

// Page tokens name the last pose returned: hex(trajectory) ":" id.
std::string EncodePageToken(const std::string& trajectory, uint64_t id) {
  return absl::StrCat(absl::BytesToHexString(trajectory), ":", id);
}

absl::StatusOr<std::pair<std::string, uint64_t>> DecodePageToken(const std::string& token) {
  const size_t colon = token.find(':');
  uint64_t id = 0;
  if (colon == std::string::npos || !absl::SimpleAtoi(token.substr(colon + 1), &id)) {
    return absl::InvalidArgumentError("page_token is malformed");
  }
  const std::string hex = token.substr(0, colon);
  if (hex.size() % 2 != 0 ||
      !std::all_of(hex.begin(), hex.end(), [](char c) { return std::isxdigit(c); })) {
    return absl::InvalidArgumentError("page_token is malformed");
  }
  return std::make_pair(absl::HexStringToBytes(hex), id);
}

maps::InitChoice FromProto(v1::Initialization init) {
  switch (init) {
    case v1::INITIALIZATION_WARM_START:
      return maps::InitChoice::kWarmStart;
    case v1::INITIALIZATION_ODOMETRY:
      return maps::InitChoice::kOdometry;
    case v1::INITIALIZATION_CHORDAL:
      return maps::InitChoice::kChordal;
    case v1::INITIALIZATION_INITIAL_GUESS:
      return maps::InitChoice::kInitialGuess;
    default:
      return maps::InitChoice::kDefault;
  }
}

class ImportReactor final : public grpc::ServerReadReactor<v1::ImportGraphRequest> {
 public:
  ImportReactor(maps::MapManager* manager, v1::ImportGraphResponse* response, size_t max_bytes,
                const wire::Authorizer* authorizer, grpc::CallbackServerContext* context)
      : manager_(manager), response_(response), max_bytes_(max_bytes), authorizer_(authorizer), context_(context) {
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client finished sending
      FinishImport();
      return;
    }
    if (request_.has_options()) {
      if (have_options_) return Fail(absl::InvalidArgumentError("options sent twice"));
      options_ = request_.options();
      have_options_ = true;
      if (auto denied = authorizer_->Check(*context_, options_.map(), auth::Role::kWrite); !denied.ok()) {
        return Fail(denied);
      }
    } else {
      if (!have_options_) {
        return Fail(absl::InvalidArgumentError("the first message must carry the options"));
      }
      if (text_.size() + request_.chunk().size() > max_bytes_) {
        return Fail(absl::ResourceExhaustedError(
            absl::StrCat("import is larger than the server's limit of ", max_bytes_, " bytes")));
      }
      text_ += request_.chunk();
    }
    StartRead(&request_);
  }

  void OnDone() override { delete this; }

 private:
  void Fail(const absl::Status& s) { Finish(ToGrpcStatus(s)); }

  void FinishImport() {
    if (!have_options_) return Fail(absl::InvalidArgumentError("no options were sent"));
    maps::ImportOptions options;
    options.trajectory = options_.trajectory();
    options.create_map = options_.create_map();
    options.repair_information = options_.repair_information();
    options.edge_id_offset = options_.edge_id_offset();
    auto result = manager_->ImportG2o(options_.map(), text_, options);
    if (!result.ok()) return Fail(result.status());
    response_->set_revision(result->revision);
    response_->set_nodes(result->nodes);
    response_->set_edges(result->edges);
    response_->set_nodes_added(result->nodes_added);
    response_->set_edges_added(result->edges_added);
    response_->set_repaired_information(result->repaired_information);
    response_->set_duplicate_edges(result->duplicate_edges);
    response_->set_nodes_without_vertex(result->nodes_without_vertex);
    Finish(grpc::Status::OK);
  }

  maps::MapManager* manager_;
  v1::ImportGraphResponse* response_;
  size_t max_bytes_;
  const wire::Authorizer* authorizer_;
  grpc::CallbackServerContext* context_;
  v1::ImportGraphRequest request_;
  v1::ImportOptions options_;
  bool have_options_ = false;
  std::string text_;
};

class ExportReactor final : public grpc::ServerWriteReactor<v1::ExportGraphResponse> {
 public:
  ExportReactor(uint64_t revision, std::string text, size_t chunk_bytes)
      : revision_(revision), text_(std::move(text)), chunk_bytes_(chunk_bytes) {
    WriteNext();
  }
  explicit ExportReactor(const absl::Status& error) { Finish(ToGrpcStatus(error)); }

  void OnWriteDone(bool ok) override {
    if (!ok) return Finish(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
    WriteNext();
  }
  void OnDone() override { delete this; }

 private:
  void WriteNext() {
    if (offset_ >= text_.size() && offset_ > 0) return Finish(grpc::Status::OK);
    response_.Clear();
    response_.set_revision(revision_);
    const size_t n = std::min(chunk_bytes_, text_.size() - offset_);
    response_.set_chunk(text_.substr(offset_, n));
    offset_ += n;
    if (n == 0) offset_ = 1;  // an empty export still sends its revision once
    StartWrite(&response_);
  }

  uint64_t revision_ = 0;
  std::string text_;
  size_t chunk_bytes_ = 1;
  size_t offset_ = 0;
  v1::ExportGraphResponse response_;
};

}  // namespace

grpc::ServerUnaryReactor* PoseGraphService::CreateMap(grpc::CallbackServerContext* context,
                                                      const v1::CreateMapRequest* request,
                                                      v1::CreateMapResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->name(), auth::Role::kWrite)) return refused;
  bool created = false;
  std::optional<maps::LiveSettings> live;
  if (request->has_settings()) {
    auto settings = FromProto(request->settings().live());
    if (!settings.ok()) return Finish(context, settings.status());
    live = *settings;
  }
  auto summary = manager_->CreateMap(request->name(), &created, live);
  if (summary.ok()) {
    ToProto(*summary, response->mutable_map());
    response->set_created(created);
  }
  return Finish(context, summary.status());
}

grpc::ServerUnaryReactor* PoseGraphService::UpdateMapSettings(grpc::CallbackServerContext* context,
                                                              const v1::UpdateMapSettingsRequest* request,
                                                              v1::MapInfo* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kAdmin)) return refused;
  auto live = FromProto(request->settings().live());
  if (!live.ok()) return Finish(context, live.status());
  auto summary = manager_->UpdateLiveSettings(request->map(), *live);
  if (summary.ok()) ToProto(*summary, response);
  return Finish(context, summary.status());
}

grpc::ServerUnaryReactor* PoseGraphService::GetMap(grpc::CallbackServerContext* context,
                                                   const v1::GetMapRequest* request,
                                                   v1::MapInfo* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->name(), auth::Role::kRead)) return refused;
  auto summary = manager_->GetMap(request->name());
  if (summary.ok()) ToProto(*summary, response);
  return Finish(context, summary.status());
}

grpc::ServerUnaryReactor* PoseGraphService::ListMaps(grpc::CallbackServerContext* context,
                                                     const v1::ListMapsRequest*,
                                                     v1::ListMapsResponse* response) {
  if (auto denied = authorizer_->CheckCaller(*context); !denied.ok()) return Finish(context, denied);
  auto identity = authorizer_->Identify(*context);
  if (!identity.ok()) return Finish(context, identity.status());
  // Only the maps the caller may read.
  for (const auto& summary : manager_->ListMaps()) {
    if (authorizer_->MayRead(*identity, summary.name)) ToProto(summary, response->add_maps());
  }
  return Finish(context, absl::OkStatus());
}

grpc::ServerUnaryReactor* PoseGraphService::DeleteMap(grpc::CallbackServerContext* context,
                                                      const v1::DeleteMapRequest* request,
                                                      v1::DeleteMapResponse*) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->name(), auth::Role::kAdmin)) return refused;
  absl::Status deleted = manager_->DeleteMap(request->name());
  if (absl::IsNotFound(deleted) && request->allow_missing()) deleted = absl::OkStatus();
  return Finish(context, deleted);
}

grpc::ServerUnaryReactor* PoseGraphService::AddTrajectory(
    grpc::CallbackServerContext* context, const v1::AddTrajectoryRequest* request,
    v1::AddTrajectoryResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  auto result = manager_->AddTrajectory(request->map(), request->name(), request->planar());
  if (result.ok()) {
    response->set_revision(result->revision);
    response->set_created(result->added > 0);
  }
  return Finish(context, result.status());
}

grpc::ServerUnaryReactor* PoseGraphService::AddNodes(grpc::CallbackServerContext* context,
                                                     const v1::AddNodesRequest* request,
                                                     v1::AddNodesResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  if (auto s = CheckWriteSize(request->nodes_size() + request->edges_size(), options_.max_items_per_write); !s.ok()) {
    return Finish(context, s);
  }
  std::vector<graph::Node> nodes;
  if (auto s = ConvertEach(request->nodes(), &nodes); !s.ok()) return Finish(context, s);
  std::vector<graph::Edge> edges;
  if (auto s = ConvertEach(request->edges(), &edges); !s.ok()) return Finish(context, s);
  auto result = manager_->AddNodes(request->map(), std::move(nodes), std::move(edges));
  if (result.ok()) {
    response->set_revision(result->revision);
    response->set_added(result->added);
    response->set_already_present(result->unchanged);
  }
  return Finish(context, result.status());
}

grpc::ServerUnaryReactor* PoseGraphService::AddEdges(grpc::CallbackServerContext* context,
                                                     const v1::AddEdgesRequest* request,
                                                     v1::AddEdgesResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  if (auto s = CheckWriteSize(request->edges_size(), options_.max_items_per_write); !s.ok()) return Finish(context, s);
  std::vector<graph::Edge> edges;
  if (auto s = ConvertEach(request->edges(), &edges); !s.ok()) return Finish(context, s);
  auto result = manager_->AddEdges(request->map(), std::move(edges));
  if (result.ok()) {
    response->set_revision(result->revision);
    response->set_added(result->added);
    response->set_already_present(result->unchanged);
  }
  return Finish(context, result.status());
}

namespace {

absl::StatusOr<maps::WriteResult> ApplyWriteRequest(maps::MapManager* manager, const v1::WriteRequest& request) {
  std::vector<graph::Node> nodes;
  if (auto s = ConvertEach(request.nodes(), &nodes); !s.ok()) return s;
  std::vector<graph::Edge> edges;
  if (auto s = ConvertEach(request.edges(), &edges); !s.ok()) return s;
  if (nodes.empty() && edges.empty()) return absl::InvalidArgumentError("no nodes and no edges in the write");
  if (nodes.empty()) return manager->AddEdges(request.map(), std::move(edges));
  return manager->AddNodes(request.map(), std::move(nodes), std::move(edges));
}

// One StreamWrites call: each write is applied as it is read (in order: the next read starts
// after it), its response queued and written one at a time. The call ends when the client
// has closed its side and every response is out.
class WriteStreamReactor final : public grpc::ServerBidiReactor<v1::WriteRequest, v1::WriteResponse> {
 public:
  WriteStreamReactor(maps::MapManager* manager, const wire::Authorizer* authorizer, grpc::CallbackServerContext* context,
                     size_t max_items)
      : manager_(manager), authorizer_(authorizer), context_(context), max_items_(max_items) {
    StartRead(&incoming_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      std::lock_guard<std::mutex> lock(mutex_);
      reads_done_ = true;
      MaybeFinishLocked();
      return;
    }
    v1::WriteResponse response;
    response.set_sequence(incoming_.sequence());
    // Each write names its map: each is authorised on its own.
    absl::Status denied = authorizer_->Check(*context_, incoming_.map(), auth::Role::kWrite);
    if (denied.ok()) denied = CheckWriteSize(incoming_.nodes_size() + incoming_.edges_size(), max_items_);
    const absl::StatusOr<maps::WriteResult> result =
        denied.ok() ? ApplyWriteRequest(manager_, incoming_) : absl::StatusOr<maps::WriteResult>(denied);
    if (result.ok()) {
      response.set_revision(result->revision);
      response.set_added(result->added);
      response.set_already_present(result->unchanged);
    } else {
      response.set_code(static_cast<int32_t>(result.status().code()));
      response.set_message(std::string(result.status().message()));
    }
    std::lock_guard<std::mutex> lock(mutex_);
    outgoing_.push_back(std::move(response));
    WriteNextLocked();
    StartRead(&incoming_);
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mutex_);
    writing_ = false;
    outgoing_.pop_front();
    if (!ok) {
      outgoing_.clear();  // the client is gone; what it wrote is applied regardless
      client_gone_ = true;
    }
    WriteNextLocked();
    MaybeFinishLocked();
  }

  void OnDone() override { delete this; }

 private:
  void WriteNextLocked() {
    if (writing_ || outgoing_.empty() || client_gone_) return;
    writing_ = true;
    StartWrite(&outgoing_.front());
  }
  void MaybeFinishLocked() {
    if (finished_ || !reads_done_ || writing_ || (!outgoing_.empty() && !client_gone_)) return;
    finished_ = true;
    Finish(client_gone_ ? grpc::Status(grpc::StatusCode::CANCELLED, "the client went away") : grpc::Status::OK);
  }

  maps::MapManager* manager_;
  const wire::Authorizer* authorizer_;
  grpc::CallbackServerContext* context_;
  size_t max_items_;
  std::mutex mutex_;
  v1::WriteRequest incoming_;
  std::deque<v1::WriteResponse> outgoing_;  // front() is being written while writing_
  bool reads_done_ = false, writing_ = false, finished_ = false, client_gone_ = false;
};

}  // namespace

grpc::ServerBidiReactor<v1::WriteRequest, v1::WriteResponse>* PoseGraphService::StreamWrites(
    grpc::CallbackServerContext* context) {
  return new WriteStreamReactor(manager_, authorizer_, context, options_.max_items_per_write);
}

PoseGraphService::~PoseGraphService() {
  std::unique_lock<std::mutex> lock(merges_mutex_);
  merges_done_.wait(lock, [this] { return merges_running_ == 0; });
}

grpc::ServerUnaryReactor* PoseGraphService::MergeMaps(grpc::CallbackServerContext* context,
                                                      const v1::MergeMapsRequest* request,
                                                      v1::MergeMapsResponse* response) {
  // The source disappears into the target: admin on the source, write on the target.
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->target(), auth::Role::kWrite)) return refused;
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->source(), auth::Role::kAdmin)) return refused;
  if (auto s = CheckWriteSize(request->links_size(), options_.max_items_per_write); !s.ok()) return Finish(context, s);
  std::vector<graph::Edge> links;
  if (auto s = ConvertEach(request->links(), &links); !s.ok()) return Finish(context, s);
  const int min_links = request->min_inter_robot_links() > 0
                            ? static_cast<int>(std::min<uint32_t>(request->min_inter_robot_links(), 1000))
                            : 3;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  {
    std::lock_guard<std::mutex> lock(merges_mutex_);
    ++merges_running_;
  }
  // The gate solves both maps: off the gRPC threads.
  std::thread([this, reactor, request, response, links = std::move(links), min_links]() mutable {
    auto result = manager_->MergeMaps(request->target(), request->source(), std::move(links), min_links);
    if (result.ok()) {
      response->set_revision(result->revision);
      response->set_reason(result->reason);
    }
    reactor->Finish(ToGrpcStatus(result.status()));
    std::lock_guard<std::mutex> lock(merges_mutex_);
    --merges_running_;
    merges_done_.notify_all();
  }).detach();
  return reactor;
}

grpc::ServerUnaryReactor* PoseGraphService::RemoveEdges(grpc::CallbackServerContext* context,
                                                        const v1::RemoveEdgesRequest* request,
                                                        v1::RemoveEdgesResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  if (auto s = CheckWriteSize(request->edge_ids_size(), options_.max_items_per_write); !s.ok()) return Finish(context, s);
  const std::vector<uint64_t> ids(request->edge_ids().begin(), request->edge_ids().end());
  auto result = manager_->RemoveEdges(request->map(), ids);
  if (result.ok()) {
    response->set_revision(result->revision);
    response->set_removed(result->added);
    response->set_already_absent(result->unchanged);
  }
  return Finish(context, result.status());
}

grpc::ServerUnaryReactor* PoseGraphService::Optimize(grpc::CallbackServerContext* context,
                                                     const v1::OptimizeRequest* request,
                                                     v1::OptimizeResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kWrite)) return refused;
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  maps::OptimizeOptions options;
  options.initialization = FromProto(request->initialization());
  if (request->max_iterations() > 10000) {
    reactor->Finish(ToGrpcStatus(absl::InvalidArgumentError("max_iterations must be <= 10000")));
    return reactor;
  }
  options.max_iterations = static_cast<int>(request->max_iterations());
  if (!v1::RobustMode_IsValid(request->robust())) {
    reactor->Finish(ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("unknown robust mode ", request->robust()))));
    return reactor;
  }
  options.robust = static_cast<solver::RobustMode>(request->robust());
  if (request->min_inter_robot_links() > 0) {
    options.min_inter_robot_links = static_cast<int>(std::min<uint32_t>(request->min_inter_robot_links(), 1000));
  }
  // The reply is sent from the map's solver thread when its solve ends.
  manager_->Optimize(request->map(), options,
                     [reactor, response](absl::StatusOr<store::OptimizationRecord> result) {
                       if (result.ok()) ToProto(*result, response->mutable_summary());
                       reactor->Finish(ToGrpcStatus(result.status()));
                     });
  return reactor;
}

grpc::ServerUnaryReactor* PoseGraphService::GetPoses(grpc::CallbackServerContext* context,
                                                     const v1::GetPosesRequest* request,
                                                     v1::GetPosesResponse* response) {
  if (auto* refused = wire::RefuseUnlessAllowed(*authorizer_, context, request->map(), auth::Role::kRead)) return refused;
  uint32_t page_size = request->page_size() == 0 ? options_.default_page_size : request->page_size();
  if (page_size > options_.max_page_size) {
    return Finish(context, absl::InvalidArgumentError(absl::StrCat(
                               "page_size must be <= ", options_.max_page_size)));
  }
  std::optional<std::pair<std::string, uint64_t>> after;
  if (!request->page_token().empty()) {
    auto decoded = DecodePageToken(request->page_token());
    if (!decoded.ok()) return Finish(context, decoded.status());
    after = *decoded;
  }
  auto page = manager_->GetPoses(request->map(), request->trajectory(), after, page_size);
  if (!page.ok()) return Finish(context, page.status());
  response->set_revision(page->optimized_revision);
  response->set_map_revision(page->map_revision);
  for (const maps::PoseRecord& p : page->poses) ToProto(p, response->add_poses());
  for (const maps::TrajectoryAnchor& a : page->anchors) ToProto(a, response->add_anchors());
  if (page->more && !page->poses.empty()) {
    response->set_next_page_token(
        EncodePageToken(page->poses.back().trajectory, page->poses.back().id));
  }
  return Finish(context, absl::OkStatus());
}

namespace {

// One WatchPoses stream: the subscription's sink. At most one update is in flight; the
// subscription merges whatever arrives meanwhile. OnDone closes the subscription before the
// reactor is deleted, so nothing reaches it afterwards.
class WatchReactor final : public grpc::ServerWriteReactor<v1::PoseUpdate>, public maps::PoseUpdateSink {
 public:
  WatchReactor() = default;
  void Start(std::shared_ptr<maps::PoseSubscription> subscription) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      subscription_ = subscription;
    }
    subscription->Start();  // the snapshot goes first
  }
  void Fail(const absl::Status& s) {
    std::lock_guard<std::mutex> lock(mutex_);
    FinishOnce(ToGrpcStatus(s));
  }

  // maps::PoseUpdateSink, called under the subscription's lock.
  void Send(const maps::PoseUpdate& update) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (finished_) return;
    message_.Clear();
    ToProto(update, &message_);
    StartWrite(&message_);
  }
  void End(const absl::Status& why) override {
    std::lock_guard<std::mutex> lock(mutex_);
    FinishOnce(ToGrpcStatus(why));
  }

  void OnWriteDone(bool ok) override {
    std::shared_ptr<maps::PoseSubscription> subscription;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!ok) return FinishOnce(grpc::Status(grpc::StatusCode::CANCELLED, "the subscriber went away"));
      subscription = subscription_;
    }
    if (subscription) subscription->Sent();
  }
  void OnCancel() override {
    std::lock_guard<std::mutex> lock(mutex_);
    FinishOnce(grpc::Status(grpc::StatusCode::CANCELLED, "the subscriber cancelled"));
  }
  void OnDone() override {
    std::shared_ptr<maps::PoseSubscription> subscription;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      subscription = subscription_;
    }
    if (subscription) subscription->Close();
    delete this;
  }

 private:
  void FinishOnce(const grpc::Status& status) {
    if (finished_) return;
    finished_ = true;
    Finish(status);
  }

  std::mutex mutex_;
  std::shared_ptr<maps::PoseSubscription> subscription_;
  v1::PoseUpdate message_;
  bool finished_ = false;
};

}  // namespace

grpc::ServerWriteReactor<v1::PoseUpdate>* PoseGraphService::WatchPoses(grpc::CallbackServerContext* context,
                                                                       const v1::WatchPosesRequest* request) {
  auto* reactor = new WatchReactor();
  if (auto denied = authorizer_->Check(*context, request->map(), auth::Role::kRead); !denied.ok()) {
    reactor->Fail(denied);
    return reactor;
  }
  auto subscription = manager_->WatchPoses(request->map(), request->trajectory(), reactor);
  if (!subscription.ok()) {
    reactor->Fail(subscription.status());
  } else {
    reactor->Start(*subscription);
  }
  return reactor;
}

grpc::ServerReadReactor<v1::ImportGraphRequest>* PoseGraphService::ImportGraph(
    grpc::CallbackServerContext* context, v1::ImportGraphResponse* response) {
  return new ImportReactor(manager_, response, options_.max_import_bytes, authorizer_, context);
}

grpc::ServerWriteReactor<v1::ExportGraphResponse>* PoseGraphService::ExportGraph(
    grpc::CallbackServerContext* context, const v1::ExportGraphRequest* request) {
  if (auto denied = authorizer_->Check(*context, request->map(), auth::Role::kRead); !denied.ok()) {
    return new ExportReactor(denied);
  }
  maps::ExportFormat format;
  switch (request->format()) {
    case v1::EXPORT_FORMAT_G2O:
      format = maps::ExportFormat::kG2o;
      break;
    case v1::EXPORT_FORMAT_TUM:
      format = maps::ExportFormat::kTum;
      break;
    case v1::EXPORT_FORMAT_KITTI:
      format = maps::ExportFormat::kKitti;
      break;
    case v1::EXPORT_FORMAT_OPEN3D:
      format = maps::ExportFormat::kOpen3d;
      break;
    default:
      return new ExportReactor(absl::InvalidArgumentError("format must be G2O, TUM, KITTI or OPEN3D"));
  }
  auto result = manager_->Export(request->map(), format, request->trajectory());
  if (!result.ok()) return new ExportReactor(result.status());
  return new ExportReactor(result->revision, std::move(result->text), options_.export_chunk_bytes);
}

}  // namespace tether::service
