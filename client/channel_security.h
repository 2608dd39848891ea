#pragma once
// How this process's clients reach the services: plain (loopback), or TLS with the server's CA,
// optionally a client certificate (mTLS) and a bearer token. Set once at start-up from the
// command line (or TETHER_* environment variables); every channel PoseGraphClient::MakeChannel
// makes uses it.

#include "absl/status/status.h"
#include "client/channel_options.h"

namespace tether::client {

// Reads the files; InvalidArgument when they are unreadable or a token is given without TLS
// (a bearer token never travels in clear).
absl::Status SetChannelSecurity(const ChannelSecurity& security);

}  // namespace tether::client
