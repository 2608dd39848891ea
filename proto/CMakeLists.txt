tether_grpc_library(tether_proto
  PROTO_ROOT ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOS tether/v1/common.proto tether/v1/pose_graph.proto tether/v1/frontend.proto)
