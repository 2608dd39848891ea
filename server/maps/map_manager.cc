#include "server/maps/map_manager.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <future>
#include <set>
#include <thread>
#include <unordered_map>
#include <unordered_set>

#include "absl/strings/str_cat.h"
#include "common/graph/g2o_io.h"
#include "server/maps/live_estimate.h"
#include "server/maps/pose_views.h"
#include "server/maps/solve_records.h"
#include "server/maps/write_checks.h"
#include "server/solver/initialization.h"
#include "server/solver/optimizer.h"

namespace tether::maps {

using graph::Edge;
using graph::Node;

struct MapManager::MapState {
  struct PendingSolve {
    OptimizeOptions options;
    OptimizeCallback done;
  };

  std::mutex mutex;  // guards everything below but the solver's copy
  store::MapRecord record;
  bool deleted = false;
  std::deque<PendingSolve> pending;
  std::condition_variable wake;
  bool stopping = false;
  std::thread worker;  // started with the first solve
  std::weak_ptr<MapState> self;  // for starting the worker from a write
  // Indexes kept with every write: edge id -> position in record.graph.edges, and each
  // trajectory's first node (lowest id) with its submitted pose, for the anchors.
  std::unordered_map<uint64_t, size_t> edge_index;
  std::map<std::string, Node> first_node;
  // Bumped when edges are removed: the solver's copy can no longer follow by appending.
  uint64_t structure_epoch = 0;
  LiveEstimate estimate;
  bool live_solve_wanted = false;
  bool unpersisted_solve = false;  // a live solve's poses are not in the store yet
  std::chrono::steady_clock::time_point last_persisted;
  // Pose updates, queued under `mutex` in the order the changes happened, offered to the
  // subscribers by whoever holds `publish_mutex` (never `mutex`).
  uint64_t next_sequence = 1;
  std::deque<std::shared_ptr<const PoseUpdate>> outbox;
  std::vector<std::shared_ptr<PoseSubscription>> subscribers;
  std::mutex publish_mutex;
  // The solver thread's own copy of the graph: it follows record.graph by appending what was
  // added since (nodes and edges are only ever appended, unless structure_epoch moves) and
  // holds the latest solve's poses. Touched by the solver thread only.
  graph::PoseGraph solver_graph;
  size_t synced_nodes = 0, synced_edges = 0;
  uint64_t synced_epoch = UINT64_MAX;  // no copy yet
};

// Runs Publish for a map when the scope ends, after the map's lock (declared later) is released.
class MapManager::PublishOnExit {
 public:
  PublishOnExit(MapManager* manager, std::shared_ptr<MapState> state) : manager_(manager), state_(std::move(state)) {}
  ~PublishOnExit() {
    if (state_) manager_->Publish(*state_);
  }
  PublishOnExit(const PublishOnExit&) = delete;
  PublishOnExit& operator=(const PublishOnExit&) = delete;

 private:
  MapManager* manager_;
  std::shared_ptr<MapState> state_;
};

namespace {

bool SameOptions(const OptimizeOptions& a, const OptimizeOptions& b) {
  return a.initialization == b.initialization && a.max_iterations == b.max_iterations &&
         a.robust == b.robust && a.min_inter_robot_links == b.min_inter_robot_links;
}

MapSummary Summarize(const store::MapRecord& record) {
  MapSummary s;
  s.name = record.name;
  s.revision = record.revision;
  s.node_count = record.graph.nodes.size();
  s.edge_count = record.graph.edges.size();
  std::map<std::string, uint64_t> counts;
  for (const Node& n : record.graph.nodes) ++counts[n.trajectory];
  for (const auto& [name, planar] : record.trajectories) {
    s.trajectories.push_back({name, planar, counts[name]});
  }
  s.last_optimization = record.last_optimization;
  s.live = record.live;
  return s;
}

solver::RobustMode RobustOf(int value) { return static_cast<solver::RobustMode>(value); }

}  // namespace

MapManager::MapManager(std::unique_ptr<store::SqliteStore> store, const ManagerOptions& options)
    : store_(std::move(store)), options_(options) {}

MapManager::~MapManager() { Shutdown(); }

absl::StatusOr<std::unique_ptr<MapManager>> MapManager::Open(const std::string& data_dir,
                                                             const ManagerOptions& options) {
  auto store = store::SqliteStore::Open(data_dir);
  if (!store.ok()) return store.status();
  auto records = (*store)->LoadAll();
  if (!records.ok()) return records.status();
  std::unique_ptr<MapManager> manager(new MapManager(std::move(*store), options));
  for (store::MapRecord& record : *records) {
    auto state = std::make_shared<MapState>();
    const std::string name = record.name;
    state->record = std::move(record);
    state->self = state;
    IndexRecord(state->record, &state->edge_index, &state->first_node);
    state->estimate.Reset(state->record.graph, state->record.optimized);
    manager->maps_.emplace(name, std::move(state));
  }
  return manager;
}

absl::StatusOr<std::shared_ptr<MapManager::MapState>> MapManager::Find(const std::string& name) {
  if (auto s = ValidateMapName(name); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(maps_mutex_);
  auto it = maps_.find(name);
  if (it == maps_.end()) return absl::NotFoundError(absl::StrCat("map '", name, "' not found"));
  return it->second;
}

absl::StatusOr<MapSummary> MapManager::CreateMap(const std::string& name, bool* created,
                                                 const std::optional<LiveSettings>& live) {
  if (auto s = ValidateMapName(name); !s.ok()) return s;
  if (live) {
    if (auto s = ValidateLiveSettings(*live); !s.ok()) return s;
  }
  std::lock_guard<std::mutex> lock(maps_mutex_);
  if (shut_down_) return absl::UnavailableError("server is shutting down");
  auto it = maps_.find(name);
  if (it != maps_.end()) {
    *created = false;
    std::lock_guard<std::mutex> state_lock(it->second->mutex);
    if (live && !(*live == it->second->record.live)) {
      return absl::AlreadyExistsError(absl::StrCat(
          "map '", name, "' exists with other live relaxation settings (UpdateMapSettings changes them)"));
    }
    return Summarize(it->second->record);
  }
  const LiveSettings settings = live.value_or(LiveSettings{});
  if (auto s = store_->CreateMap(name, settings); !s.ok()) return s;
  auto state = std::make_shared<MapState>();
  state->record.name = name;
  state->record.revision = 1;
  state->record.live = settings;
  state->self = state;
  maps_.emplace(name, state);
  *created = true;
  return Summarize(state->record);
}

absl::StatusOr<MapSummary> MapManager::UpdateLiveSettings(const std::string& map, const LiveSettings& live) {
  if (auto s = ValidateLiveSettings(live); !s.ok()) return s;
  auto state = Find(map);
  if (!state.ok()) return state.status();
  MapState& st = **state;
  {
    std::lock_guard<std::mutex> lock(st.mutex);
    if (!(live == st.record.live)) {
      if (auto s = store_->SaveLiveSettings(map, live); !s.ok()) return s;
      st.record.live = live;
      // Switched on with changes not solved yet: catch up now.
      if (live.enabled && st.record.last_optimization.revision != st.record.revision && !st.record.graph.nodes.empty()) {
        st.live_solve_wanted = true;
        if (!st.worker.joinable()) st.worker = std::thread([this, s = *state] { SolverLoop(s); });
      }
    }
    MapSummary summary = Summarize(st.record);
    st.wake.notify_one();
    return summary;
  }
}

absl::StatusOr<MapSummary> MapManager::GetMap(const std::string& name) {
  auto state = Find(name);
  if (!state.ok()) return state.status();
  std::lock_guard<std::mutex> lock((*state)->mutex);
  return Summarize((*state)->record);
}

std::vector<MapSummary> MapManager::ListMaps() {
  std::vector<std::shared_ptr<MapState>> states;
  {
    std::lock_guard<std::mutex> lock(maps_mutex_);
    for (auto& [name, state] : maps_) states.push_back(state);
  }
  std::vector<MapSummary> out;
  for (auto& state : states) {
    std::lock_guard<std::mutex> lock(state->mutex);
    out.push_back(Summarize(state->record));
  }
  return out;
}

absl::Status MapManager::DeleteMap(const std::string& name) {
  std::shared_ptr<MapState> state;
  {
    auto found = Find(name);
    if (!found.ok()) return found.status();
    state = *found;
    if (auto s = store_->DeleteMap(name); !s.ok()) return s;
    std::lock_guard<std::mutex> lock(maps_mutex_);
    maps_.erase(name);
  }
  std::vector<std::shared_ptr<PoseSubscription>> subscribers;
  {
    std::lock_guard<std::mutex> lock(state->mutex);
    state->deleted = true;
    state->stopping = true;
    subscribers.swap(state->subscribers);
  }
  for (auto& sub : subscribers) sub->End(absl::NotFoundError(absl::StrCat("map '", name, "' was deleted")));
  state->wake.notify_all();
  if (state->worker.joinable()) state->worker.join();
  return absl::OkStatus();
}

absl::StatusOr<WriteResult> MapManager::ApplyWrite(MapState& state, store::MapWrite write,
                                                   uint32_t unchanged) {
  WriteResult result;
  result.unchanged = unchanged;
  const bool changes = !write.new_trajectories.empty() || !write.new_nodes.empty() ||
                       !write.new_edges.empty() || !write.removed_edge_ids.empty();
  if (!changes) {
    result.revision = state.record.revision;
    return result;
  }
  write.new_revision = state.record.revision + 1;
  if (auto s = store_->Apply(state.record.name, write); !s.ok()) return s;
  store::MapRecord& r = state.record;
  r.revision = write.new_revision;
  result.added = static_cast<uint32_t>(write.new_trajectories.size() + write.new_nodes.size() +
                                       write.new_edges.size() + write.removed_edge_ids.size());
  result.revision = r.revision;
  for (const auto& [name, planar] : write.new_trajectories) r.trajectories[name] = planar;
  const size_t first_new_node = r.graph.nodes.size(), first_new_edge = r.graph.edges.size();
  for (Node& n : write.new_nodes) {
    auto [it, inserted] = state.first_node.emplace(n.trajectory, n);
    if (!inserted && n.id < it->second.id) it->second = n;
    r.graph.AddNode(std::move(n));
  }
  for (Edge& e : write.new_edges) {
    state.edge_index.emplace(e.id, r.graph.edges.size());
    r.graph.edges.push_back(std::move(e));
  }
  bool needs_solve = false;
  if (!write.removed_edge_ids.empty()) {
    const std::unordered_set<uint64_t> removed(write.removed_edge_ids.begin(),
                                               write.removed_edge_ids.end());
    r.graph.edges.erase(std::remove_if(r.graph.edges.begin(), r.graph.edges.end(),
                                       [&](const Edge& e) { return removed.count(e.id) > 0; }),
                        r.graph.edges.end());
    state.edge_index.clear();
    for (size_t i = 0; i < r.graph.edges.size(); ++i) state.edge_index.emplace(r.graph.edges[i].id, i);
    ++state.structure_epoch;
    needs_solve = true;
  }
  // The new nodes' estimates, at once; a solve in the background when the new edges need one.
  const LiveEstimate::Change change = state.estimate.Add(
      r.graph, r.optimized,
      std::vector<Node>(r.graph.nodes.begin() + static_cast<std::ptrdiff_t>(first_new_node), r.graph.nodes.end()),
      std::vector<Edge>(r.graph.edges.begin() + static_cast<std::ptrdiff_t>(std::min(first_new_edge, r.graph.edges.size())),
                        r.graph.edges.end()));
  needs_solve = needs_solve || change.needs_solve;
  if (!change.placed.empty() && !state.subscribers.empty()) {
    auto update = std::make_shared<PoseUpdate>();
    update->cause = PoseUpdate::Cause::kComposed;
    update->sequence = state.next_sequence++;
    update->map_revision = r.revision;
    update->solved_revision = r.last_optimization.revision;
    std::unordered_set<uint64_t> seen;
    for (uint64_t id : change.placed) {
      if (!seen.insert(id).second) continue;
      if (const Node* n = r.graph.FindNode(id)) update->poses.push_back(LatestPose(r, state.estimate, *n));
    }
    state.outbox.push_back(std::move(update));
  }
  if (r.live.enabled && needs_solve && !state.stopping) {
    state.live_solve_wanted = true;
    if (!state.worker.joinable()) {
      if (std::shared_ptr<MapState> self = state.self.lock()) state.worker = std::thread([this, self] { SolverLoop(self); });
    }
    state.wake.notify_one();
  }
  return result;
}

void MapManager::Publish(MapState& state) {
  std::lock_guard<std::mutex> publishing(state.publish_mutex);
  for (;;) {
    std::shared_ptr<const PoseUpdate> update;
    std::vector<std::shared_ptr<PoseSubscription>> subscribers;
    {
      std::lock_guard<std::mutex> lock(state.mutex);
      if (state.outbox.empty()) return;
      update = std::move(state.outbox.front());
      state.outbox.pop_front();
      auto& subs = state.subscribers;
      subs.erase(std::remove_if(subs.begin(), subs.end(), [](const auto& sub) { return sub->closed(); }), subs.end());
      subscribers = subs;
    }
    for (auto& sub : subscribers) sub->Offer(*update);
  }
}

absl::StatusOr<WriteResult> MapManager::AddTrajectory(const std::string& map,
                                                      const std::string& name, bool planar) {
  if (auto s = ValidateTrajectoryName(name); !s.ok()) return s;
  auto state = Find(map);
  if (!state.ok()) return state.status();
  PublishOnExit publish(this, *state);
  std::lock_guard<std::mutex> lock((*state)->mutex);
  auto it = (*state)->record.trajectories.find(name);
  if (it != (*state)->record.trajectories.end()) {
    if (it->second != planar) {
      return absl::AlreadyExistsError(absl::StrCat("trajectory '", name, "' already exists as ",
                                                   it->second ? "planar" : "3D"));
    }
    return ApplyWrite(**state, {}, 1);
  }
  store::MapWrite write;
  write.new_trajectories.emplace_back(name, planar);
  return ApplyWrite(**state, std::move(write), 0);
}

absl::StatusOr<WriteResult> MapManager::AddNodes(const std::string& map, std::vector<graph::Node> nodes,
                                                 std::vector<graph::Edge> edges) {
  if (nodes.empty()) return absl::InvalidArgumentError("no nodes in the request");
  auto state = Find(map);
  if (!state.ok()) return state.status();
  PublishOnExit publish(this, *state);
  std::lock_guard<std::mutex> lock((*state)->mutex);
  store::MapWrite write;
  uint32_t unchanged = 0;
  const store::MapRecord& record = (*state)->record;
  if (auto s = ClassifyNodes(record, record.trajectories, nodes, &write.new_nodes, &unchanged);
      !s.ok()) {
    return s;
  }
  if (!edges.empty()) {
    std::unordered_map<uint64_t, const Node*> batch;
    for (const Node& n : write.new_nodes) batch.emplace(n.id, &n);
    if (auto s = ClassifyEdges(record, (*state)->edge_index, batch, edges, &write.new_edges, &unchanged); !s.ok()) {
      return s;
    }
  }
  return ApplyWrite(**state, std::move(write), unchanged);
}

absl::StatusOr<WriteResult> MapManager::AddEdges(const std::string& map,
                                                 std::vector<graph::Edge> edges) {
  if (edges.empty()) return absl::InvalidArgumentError("no edges in the request");
  auto state = Find(map);
  if (!state.ok()) return state.status();
  PublishOnExit publish(this, *state);
  std::lock_guard<std::mutex> lock((*state)->mutex);
  store::MapWrite write;
  uint32_t unchanged = 0;
  if (auto s = ClassifyEdges((*state)->record, (*state)->edge_index, {}, edges, &write.new_edges, &unchanged); !s.ok()) {
    return s;
  }
  return ApplyWrite(**state, std::move(write), unchanged);
}

absl::StatusOr<MergeMapsResult> MapManager::MergeMaps(const std::string& target,
                                                      const std::string& source,
                                                      std::vector<graph::Edge> links, int min_links) {
  if (target == source) return absl::InvalidArgumentError("a map cannot merge with itself");
  if (links.empty()) return absl::InvalidArgumentError("no links between the maps in the request");
  auto to = Find(target);
  if (!to.ok()) return to.status();
  auto from = Find(source);
  if (!from.ok()) return from.status();
  MergeMapsResult result;
  // Checked and copied under both maps' locks; solved without them, so that writers of either
  // map never wait for the gate; written only if neither map changed in between.
  store::MapWrite write;
  uint32_t unchanged = 0;
  graph::PoseGraph combined;
  std::set<std::string> source_names;
  uint64_t target_revision = 0, source_revision = 0;
  {
    std::scoped_lock lock((*to)->mutex, (*from)->mutex);
    store::MapRecord& t = (*to)->record;
    const store::MapRecord& src = (*from)->record;
    target_revision = t.revision;
    source_revision = src.revision;
    // The source's trajectories must be new to the target, or already moved there whole.
    std::map<std::string, bool> trajectories = t.trajectories;
    for (const auto& [name, planar] : src.trajectories) {
      auto it = t.trajectories.find(name);
      if (it == t.trajectories.end()) {
        trajectories[name] = planar;
        write.new_trajectories.emplace_back(name, planar);
      } else if (it->second != planar) {
        return absl::FailedPreconditionError(absl::StrCat("trajectory '", name, "' is in both maps"));
      }
    }
    std::vector<Node> nodes = src.graph.nodes;
    for (const Node& n : nodes) {
      if (t.trajectories.count(n.trajectory) && !t.graph.FindNode(n.id)) {
        return absl::FailedPreconditionError(
            absl::StrCat("trajectory '", n.trajectory, "' is in both maps with different nodes"));
      }
    }
    if (auto s = ClassifyNodes(t, trajectories, nodes, &write.new_nodes, &unchanged); !s.ok()) {
      return absl::FailedPreconditionError(absl::StrCat("the maps clash: ", s.message()));
    }
    std::unordered_map<uint64_t, const Node*> batch;
    for (const Node& n : write.new_nodes) batch[n.id] = &n;
    for (graph::Edge& e : links) {
      const bool from_target = t.graph.FindNode(e.from_id) != nullptr, to_target = t.graph.FindNode(e.to_id) != nullptr;
      const bool from_source = src.graph.FindNode(e.from_id) != nullptr, to_source = src.graph.FindNode(e.to_id) != nullptr;
      if (!((from_target && to_source) || (from_source && to_target))) {
        return absl::InvalidArgumentError(
            absl::StrCat("link ", e.id, " must join a node of '", target, "' and one of '", source, "'"));
      }
      e.kind = graph::EdgeKind::kInterRobot;
    }
    std::vector<Edge> edges = src.graph.edges;
    edges.insert(edges.end(), links.begin(), links.end());
    if (auto s = ClassifyEdges(t, (*to)->edge_index, batch, edges, &write.new_edges, &unchanged); !s.ok()) {
      return absl::FailedPreconditionError(absl::StrCat("the maps clash: ", s.message()));
    }
    // Judge the links on both maps' latest poses, as one graph.
    for (const MapState* state : {to->get(), from->get()}) {
      const store::MapRecord* record = &state->record;
      for (const PoseRecord& p : LatestPoses(*record, state->estimate)) {
        Node n = *record->graph.FindNode(p.id);
        n.T_map_node = p.T_map_node;
        if (!combined.FindNode(n.id)) combined.AddNode(std::move(n));
      }
      for (const Edge& e : record->graph.edges) combined.edges.push_back(e);
    }
    for (const Edge& e : links) combined.edges.push_back(e);
    for (const auto& [name, planar] : src.trajectories) source_names.insert(name);
  }
  solver::OptimizerOptions solver_options;
  solver_options.num_threads = options_.solver_threads;
  solver_options.robust = solver::RobustMode::kGnc;
  solver_options.merge_gate.min_links = std::max(2, min_links);
  auto summary = solver::Optimize(&combined, solver_options);
  if (!summary.ok()) return summary.status();
  for (const solver::ComponentLink& link : summary->merges) {
    const bool a_source = source_names.count(link.trajectories_a.front()) > 0;
    const bool b_source = source_names.count(link.trajectories_b.front()) > 0;
    if (a_source == b_source) continue;  // within one of the maps
    result.reason = link.reason;
    result.merged = result.merged || link.merged;
  }
  if (!result.merged) {
    return absl::FailedPreconditionError(
        absl::StrCat("maps '", target, "' and '", source, "' not merged: ",
                     result.reason.empty() ? "no link joins them" : result.reason));
  }
  {
    PublishOnExit publish(this, *to);
    std::scoped_lock lock((*to)->mutex, (*from)->mutex);
    if ((*to)->record.revision != target_revision || (*from)->record.revision != source_revision) {
      return absl::AbortedError("a map changed while the merge was judged: retry the merge");
    }
    auto written = ApplyWrite(**to, std::move(write), unchanged);
    if (!written.ok()) return written.status();
    result.revision = written->revision;
  }
  // The source is in the target now; a crash before this delete leaves it to a retry.
  if (auto s = DeleteMap(source); !s.ok()) return s;
  return result;
}

absl::StatusOr<WriteResult> MapManager::RemoveEdges(const std::string& map,
                                                    const std::vector<uint64_t>& edge_ids) {
  if (edge_ids.empty()) return absl::InvalidArgumentError("no edge ids in the request");
  auto state = Find(map);
  if (!state.ok()) return state.status();
  PublishOnExit publish(this, *state);
  std::lock_guard<std::mutex> lock((*state)->mutex);
  const std::unordered_map<uint64_t, size_t>& present = (*state)->edge_index;
  store::MapWrite write;
  uint32_t absent = 0;
  std::unordered_set<uint64_t> seen;
  for (uint64_t id : edge_ids) {
    if (!seen.insert(id).second) continue;
    if (present.count(id)) {
      write.removed_edge_ids.push_back(id);
    } else {
      ++absent;
    }
  }
  return ApplyWrite(**state, std::move(write), absent);
}

absl::StatusOr<ImportResult> MapManager::ImportG2o(const std::string& map, const std::string& text,
                                                   const ImportOptions& options) {
  const std::string trajectory = options.trajectory.empty() ? "default" : options.trajectory;
  if (auto s = ValidateTrajectoryName(trajectory); !s.ok()) return s;
  if (auto s = ValidateMapName(map); !s.ok()) return s;
  if (!options.create_map) {
    if (auto found = Find(map); !found.ok()) return found.status();
  }
  graph::G2oReadOptions read_options;
  read_options.trajectory = trajectory;
  read_options.information_policy = options.repair_information
                                         ? graph::InformationPolicy::kRepair
                                         : graph::InformationPolicy::kRefuse;
  auto parsed = graph::ReadG2o(text, "import", read_options);
  if (!parsed.ok()) return parsed.status();
  graph::PoseGraph& g = parsed->graph;
  if (g.nodes.empty()) return absl::InvalidArgumentError("import: the file has no nodes");
  const bool planar = g.nodes.front().planar;

  // Nodes without a VERTEX line get their initial guess by composing odometry.
  if (parsed->report.nodes_without_vertex > 0) {
    graph::PoseGraph composed = g;
    if (auto s = solver::OdometryInitialize(&composed, parsed->fixed_ids); !s.ok()) return s;
    for (size_t i = 0; i < g.nodes.size(); ++i) {
      if (!parsed->has_initial_pose[i]) g.nodes[i].T_map_node = composed.nodes[i].T_map_node;
    }
  }
  for (Edge& e : g.edges) {
    if (e.id > UINT64_MAX - options.edge_id_offset) {
      return absl::InvalidArgumentError("import: edge_id_offset makes edge ids overflow");
    }
    e.id += options.edge_id_offset;
  }

  if (options.create_map) {
    bool created = false;
    if (auto s = CreateMap(map, &created); !s.ok()) return s.status();
  }
  auto state = Find(map);
  if (!state.ok()) return state.status();
  PublishOnExit publish(this, *state);
  std::lock_guard<std::mutex> lock((*state)->mutex);
  const store::MapRecord& record = (*state)->record;
  store::MapWrite write;
  auto traj = record.trajectories.find(trajectory);
  if (traj == record.trajectories.end()) {
    write.new_trajectories.emplace_back(trajectory, planar);
  } else if (traj->second != planar) {
    return absl::FailedPreconditionError(
        absl::StrCat("import: trajectory '", trajectory, "' is ", traj->second ? "planar" : "3D",
                     " but the file is ", planar ? "2D" : "3D"));
  }
  uint32_t unchanged_nodes = 0, unchanged_edges = 0;
  std::map<std::string, bool> trajectories = record.trajectories;
  trajectories[trajectory] = planar;
  if (auto s = ClassifyNodes(record, trajectories, g.nodes, &write.new_nodes, &unchanged_nodes);
      !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("import: ", s.message()));
  }
  std::unordered_map<uint64_t, const Node*> batch_nodes;
  for (const Node& n : write.new_nodes) batch_nodes.emplace(n.id, &n);
  if (auto s = ClassifyEdges(record, (*state)->edge_index, batch_nodes, g.edges, &write.new_edges, &unchanged_edges);
      !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("import: ", s.message()));
  }
  ImportResult result;
  result.nodes = g.nodes.size();
  result.edges = g.edges.size();
  result.nodes_added = write.new_nodes.size();
  result.edges_added = write.new_edges.size();
  result.repaired_information = parsed->report.repaired_information;
  result.duplicate_edges = parsed->report.duplicate_edges;
  result.nodes_without_vertex = parsed->report.nodes_without_vertex;
  auto applied = ApplyWrite(**state, std::move(write), unchanged_nodes + unchanged_edges);
  if (!applied.ok()) return applied.status();
  result.revision = applied->revision;
  return result;
}

void MapManager::Optimize(const std::string& map, const OptimizeOptions& options,
                          OptimizeCallback done) {
  auto state = Find(map);
  if (!state.ok()) {
    done(state.status());
    return;
  }
  std::shared_ptr<MapState> st = *state;
  {
    std::lock_guard<std::mutex> lock(st->mutex);
    if (st->stopping) {
      done(absl::UnavailableError("server is shutting down"));
      return;
    }
    if (st->record.graph.nodes.empty()) {
      done(absl::FailedPreconditionError(
          absl::StrCat("map '", map, "' has no nodes to optimise")));
      return;
    }
    st->pending.push_back({options, std::move(done)});
    if (!st->worker.joinable()) st->worker = std::thread([this, st] { SolverLoop(st); });
  }
  st->wake.notify_one();
}

absl::StatusOr<store::OptimizationRecord> MapManager::OptimizeAndWait(
    const std::string& map, const OptimizeOptions& options) {
  std::promise<absl::StatusOr<store::OptimizationRecord>> promise;
  auto future = promise.get_future();
  Optimize(map, options, [&promise](absl::StatusOr<store::OptimizationRecord> r) {
    promise.set_value(std::move(r));
  });
  return future.get();
}

namespace {

std::vector<std::pair<uint64_t, Pose3>> PoseList(const std::unordered_map<uint64_t, Pose3>& poses) {
  return {poses.begin(), poses.end()};
}

}  // namespace

// Brings the solver's copy up to date, with the map's lock held: appends what was added since,
// starting from the current estimates; copies it whole after edges were removed or for a cold
// start.
void MapManager::SyncSolverGraph(MapState& state, bool warm) {
  graph::PoseGraph& working = state.solver_graph;
  const store::MapRecord& r = state.record;
  const bool follow = warm && state.synced_epoch == state.structure_epoch &&
                      state.synced_nodes <= r.graph.nodes.size() && state.synced_edges <= r.graph.edges.size();
  size_t first_new_node = state.synced_nodes, first_new_edge = state.synced_edges;
  if (!follow) {
    working = r.graph;
    first_new_node = warm ? 0 : working.nodes.size();
    first_new_edge = working.edges.size();
  }
  for (size_t i = first_new_node; i < r.graph.nodes.size(); ++i) {
    if (i >= working.nodes.size()) working.AddNode(r.graph.nodes[i]);
    if (warm) working.nodes[i].T_map_node = *state.estimate.Estimate(r.graph, r.optimized, r.graph.nodes[i].id);
  }
  for (size_t i = first_new_edge; i < r.graph.edges.size(); ++i) working.edges.push_back(r.graph.edges[i]);
  state.synced_nodes = working.nodes.size();
  state.synced_edges = working.edges.size();
  state.synced_epoch = state.structure_epoch;
}

// Makes a solve the map's: stored (a live one at most every persist interval), its poses
// swapped in (the old ones left in *solved, freed off the lock), the nodes added meanwhile
// recomposed, the update queued for the watchers. Takes the map's lock.
absl::StatusOr<store::OptimizationRecord> MapManager::AdoptSolve(
    MapState& state, const store::OptimizationRecord& record, std::unordered_map<uint64_t, Pose3>* solved,
    const std::unordered_map<std::string, uint64_t>& latest_solved, const std::shared_ptr<PoseUpdate>& update, bool live) {
  const auto persist_interval = std::chrono::duration<double>(options_.live_persist_interval_s);
  absl::StatusOr<store::OptimizationRecord> result = absl::InternalError("solve produced no result");
  std::lock_guard<std::mutex> lock(state.mutex);
  const auto now = std::chrono::steady_clock::now();
  if (state.deleted) {
    result = absl::NotFoundError("map was deleted during the solve");
  } else if (live && now - state.last_persisted < persist_interval) {
    state.unpersisted_solve = true;  // written when the interval is up or the map idles
    result = record;
  } else if (auto s = store_->SaveOptimization(state.record.name, record, PoseList(*solved)); !s.ok()) {
    result = s;
  } else {
    state.unpersisted_solve = false;
    state.last_persisted = now;
    result = record;
  }
  if (result.ok()) {
    state.record.last_optimization = record;
    state.record.optimized.swap(*solved);  // the old poses are freed off the lock
    // Nodes added while the solve ran move with the poses they were composed from.
    const store::MapRecord& r = state.record;
    for (uint64_t id : state.estimate.Recompose(r.graph, r.optimized, latest_solved)) {
      if (const Node* n = r.graph.FindNode(id)) update->poses.push_back(LatestPose(r, state.estimate, *n));
    }
    update->map_revision = r.revision;
    update->sequence = state.next_sequence++;
    if (!state.subscribers.empty()) state.outbox.push_back(update);
  }
  return result;
}

void MapManager::SolverLoop(std::shared_ptr<MapState> st) {
  const auto persist_interval = std::chrono::duration<double>(options_.live_persist_interval_s);
  // Writes the latest live solve's poses to the store; with the map's lock held.
  const auto persist = [&] {
    if (!st->unpersisted_solve || st->deleted) return;
    if (auto s = store_->SaveOptimization(st->record.name, st->record.last_optimization, PoseList(st->record.optimized));
        !s.ok()) {
      return;  // kept for the next chance; the graph itself is durable
    }
    st->unpersisted_solve = false;
    st->last_persisted = std::chrono::steady_clock::now();
  };
  graph::PoseGraph& working = st->solver_graph;
  using Clock = std::chrono::steady_clock;
  Clock::time_point next_live_solve = Clock::now();
  const double duty = std::clamp(options_.live_duty_cycle, 0.05, 1.0);
  for (;;) {
    std::vector<MapState::PendingSolve> batch;
    uint64_t revision = 0;
    store::OptimizationRecord last;
    OptimizeOptions options;
    bool live = false, warm = false;
    std::map<std::string, bool> trajectories;
    std::map<std::string, Node> first_node;
    {
      std::unique_lock<std::mutex> lock(st->mutex);
      const auto ready = [&] { return st->stopping || !st->pending.empty() || st->live_solve_wanted; };
      while (!ready()) {
        if (!st->unpersisted_solve) {
          st->wake.wait(lock, ready);
        } else if (!st->wake.wait_for(lock, persist_interval, ready)) {
          persist();  // the map went idle
        }
      }
      // Live solves keep to a duty cycle: after one that took d seconds the next waits
      // d * (1 / duty - 1), so that a stream of writes keeps CPU for itself (bursts coalesce
      // meanwhile). Asked-for solves and stopping do not wait.
      const auto live_only = [&] { return !st->stopping && st->pending.empty(); };
      if (live_only() && Clock::now() < next_live_solve) {
        st->wake.wait_until(lock, next_live_solve, [&] { return !live_only(); });
      }
      if (st->stopping) {
        persist();
        const absl::Status why = st->deleted
                                     ? absl::NotFoundError("map was deleted during the solve")
                                     : absl::UnavailableError("server is shutting down");
        std::deque<MapState::PendingSolve> left;
        left.swap(st->pending);
        lock.unlock();
        for (auto& p : left) p.done(why);
        return;
      }
      if (!st->pending.empty()) {
        // Coalesce every queued request with the same options into one solve.
        options = st->pending.front().options;
        std::deque<MapState::PendingSolve> rest;
        for (auto& p : st->pending) {
          if (SameOptions(p.options, options)) {
            batch.push_back(std::move(p));
          } else {
            rest.push_back(std::move(p));
          }
        }
        st->pending.swap(rest);
      } else {
        // Every write since the request is in the solve below: one solve answers the burst.
        live = true;
        st->live_solve_wanted = false;
        const LiveSettings& l = st->record.live;
        options.max_iterations = l.max_iterations;
        options.robust = RobustOf(l.robust);
        options.min_inter_robot_links = l.min_inter_robot_links;
      }
      revision = st->record.revision;
      last = st->record.last_optimization;
      warm = options.initialization == InitChoice::kWarmStart ||
             (options.initialization == InitChoice::kDefault && last.revision != 0);
      if (warm && last.revision == revision && last.robust == static_cast<int>(options.robust) &&
          last.min_inter_robot_links == options.min_inter_robot_links) {
        // Nothing changed since the last solve: its result stands.
        lock.unlock();
        for (auto& p : batch) p.done(last);
        continue;
      }
      SyncSolverGraph(*st, warm);
      trajectories = st->record.trajectories;
      first_node = st->first_node;
    }

    std::vector<Pose3> before;
    before.reserve(working.nodes.size());
    for (const Node& n : working.nodes) before.push_back(n.T_map_node);
    InitChoice used = options.initialization;
    if (used == InitChoice::kDefault) {
      used = last.revision == 0 ? InitChoice::kChordal : InitChoice::kWarmStart;
    }
    const solver::OptimizerOptions solver_options =
        SolverOptionsFor(options, used, options_.solver_threads, options_.default_max_iterations);
    const Clock::time_point solve_started = Clock::now();
    auto summary = solver::Optimize(&working, solver_options);
    if (live) {
      const auto took = Clock::now() - solve_started;
      next_live_solve = Clock::now() + std::chrono::duration_cast<Clock::duration>(took * (1.0 / duty - 1.0));
    }
    absl::StatusOr<store::OptimizationRecord> result =
        absl::InternalError("solve produced no result");
    if (!summary.ok()) {
      result = summary.status();
      std::lock_guard<std::mutex> lock(st->mutex);
      st->synced_epoch = UINT64_MAX;  // the copy holds a failed solve's poses
    } else {
      const store::OptimizationRecord record = RecordOfSolve(*summary, revision, used, options);
      // Off the lock: the solved poses, those that moved, every trajectory's anchor.
      SolvedPoses collected = CollectSolved(working, before, warm, revision, trajectories, first_node, record.held_edge_ids);
      result = AdoptSolve(*st, record, &collected.solved, collected.latest_solved, collected.update, live);
      Publish(*st);
    }
    for (auto& p : batch) p.done(result);
  }
}

absl::StatusOr<std::shared_ptr<PoseSubscription>> MapManager::WatchPoses(const std::string& map,
                                                                         const std::string& trajectory,
                                                                         PoseUpdateSink* sink) {
  auto state = Find(map);
  if (!state.ok()) return state.status();
  MapState& st = **state;
  auto subscription = std::make_shared<PoseSubscription>(trajectory, sink);
  std::lock_guard<std::mutex> lock(st.mutex);
  const store::MapRecord& r = st.record;
  if (!trajectory.empty() && !r.trajectories.count(trajectory)) {
    return absl::NotFoundError(absl::StrCat("trajectory '", trajectory, "' not found in map '", map, "'"));
  }
  if (st.stopping) return absl::UnavailableError("server is shutting down");
  // The snapshot takes the next sequence number: updates queued before it are older than it
  // and leave it unchanged.
  PoseUpdate snapshot;
  snapshot.cause = PoseUpdate::Cause::kSnapshot;
  snapshot.sequence = st.next_sequence++;
  snapshot.map_revision = r.revision;
  snapshot.solved_revision = r.last_optimization.revision;
  snapshot.poses = LatestPoses(r, st.estimate);
  snapshot.anchors = Anchors(r, st.first_node);
  subscription->Offer(snapshot);
  st.subscribers.push_back(subscription);
  return subscription;
}

void MapManager::EndWatches(const absl::Status& why) {
  std::vector<std::shared_ptr<MapState>> states;
  {
    std::lock_guard<std::mutex> lock(maps_mutex_);
    for (auto& [name, state] : maps_) states.push_back(state);
  }
  for (auto& st : states) {
    std::vector<std::shared_ptr<PoseSubscription>> subscribers;
    {
      std::lock_guard<std::mutex> lock(st->mutex);
      subscribers.swap(st->subscribers);
    }
    for (auto& sub : subscribers) sub->End(why);
  }
}

absl::StatusOr<PosesPage> MapManager::GetPoses(
    const std::string& map, const std::string& trajectory,
    const std::optional<std::pair<std::string, uint64_t>>& after, size_t limit) {
  auto state = Find(map);
  if (!state.ok()) return state.status();
  std::vector<PoseRecord> poses;
  PosesPage page;
  {
    std::lock_guard<std::mutex> lock((*state)->mutex);
    const store::MapRecord& r = (*state)->record;
    if (!trajectory.empty() && !r.trajectories.count(trajectory)) {
      return absl::NotFoundError(
          absl::StrCat("trajectory '", trajectory, "' not found in map '", map, "'"));
    }
    poses = LatestPoses(r, (*state)->estimate);
    page.optimized_revision = r.last_optimization.revision;
    page.map_revision = r.revision;
    for (TrajectoryAnchor& a : Anchors(r, (*state)->first_node)) {
      if (trajectory.empty() || a.trajectory == trajectory) page.anchors.push_back(std::move(a));
    }
  }
  for (PoseRecord& p : poses) {
    if (!trajectory.empty() && p.trajectory != trajectory) continue;
    if (after && std::make_pair(p.trajectory, p.id) <= *after) continue;
    if (page.poses.size() == limit) {
      page.more = true;
      break;
    }
    page.poses.push_back(std::move(p));
  }
  return page;
}

absl::StatusOr<ExportResult> MapManager::Export(const std::string& map, ExportFormat format,
                                                const std::string& trajectory) {
  auto state = Find(map);
  if (!state.ok()) return state.status();
  graph::PoseGraph g;
  ExportResult result;
  std::string chosen = trajectory;
  {
    std::lock_guard<std::mutex> lock((*state)->mutex);
    const store::MapRecord& r = (*state)->record;
    if (r.graph.nodes.empty()) {
      return absl::FailedPreconditionError(absl::StrCat("map '", map, "' has no nodes"));
    }
    const bool whole_graph = format == ExportFormat::kG2o || format == ExportFormat::kOpen3d;
    if (!whole_graph && chosen.empty()) {
      if (r.trajectories.size() != 1) {
        return absl::InvalidArgumentError(
            "the map has several trajectories: name the one to export");
      }
      chosen = r.trajectories.begin()->first;
    }
    if (!chosen.empty() && !r.trajectories.count(chosen)) {
      return absl::NotFoundError(absl::StrCat("trajectory '", chosen, "' not found"));
    }
    g = r.graph;
    for (Node& n : g.nodes) {
      auto it = r.optimized.find(n.id);
      if (it != r.optimized.end()) n.T_map_node = it->second;
    }
    result.revision = r.last_optimization.revision;
  }
  if (format == ExportFormat::kG2o || format == ExportFormat::kOpen3d) {
    if (!chosen.empty()) {  // only that trajectory's nodes and the edges among them
      graph::PoseGraph sub;
      for (const Node& n : g.nodes)
        if (n.trajectory == chosen) sub.AddNode(n);
      for (const Edge& e : g.edges)
        if (sub.FindNode(e.from_id) && sub.FindNode(e.to_id)) sub.edges.push_back(e);
      g = std::move(sub);
    }
    result.text = format == ExportFormat::kG2o ? graph::WriteG2o(g) : graph::WriteOpen3dPoseGraph(g);
    return result;
  }
  std::vector<Node> nodes;
  for (const Node& n : g.nodes)
    if (n.trajectory == chosen) nodes.push_back(n);
  std::sort(nodes.begin(), nodes.end(), [](const Node& a, const Node& b) {
    return a.stamp_ns != b.stamp_ns ? a.stamp_ns < b.stamp_ns : a.id < b.id;
  });
  result.text = format == ExportFormat::kTum ? graph::WriteTum(nodes) : graph::WriteKitti(nodes);
  return result;
}

void MapManager::Shutdown() {
  std::vector<std::shared_ptr<MapState>> states;
  {
    std::lock_guard<std::mutex> lock(maps_mutex_);
    shut_down_ = true;
    for (auto& [name, state] : maps_) states.push_back(state);
  }
  for (auto& st : states) {
    {
      std::lock_guard<std::mutex> lock(st->mutex);
      st->stopping = true;
    }
    st->wake.notify_all();
    if (st->worker.joinable()) st->worker.join();
  }
}

}  // namespace tether::maps
