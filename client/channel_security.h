#pragma once
// How this process's clients reach the services: plain (loopback), or TLS with the server's CA,
// optionally a client certificate (mTLS) and a bearer token. Set once at start-up from the
// command line (or TETHER_* environment variables); every channel PoseGraphClient::MakeChannel
// makes uses it.

#include <string>

#include <CLI/CLI.hpp>

#include "absl/status/status.h"

namespace tether::client {

struct ChannelSecurity {
  std::string ca_file;    // PEM: the CA that signed the server's certificate; set: TLS
  std::string cert_file;  // PEM client certificate and key, for mTLS
  std::string key_file;
  std::string token_file;  // a bearer token, on its first line
  std::string server_name;  // the name to check the certificate against, when not the host
};

// Adds --PREFIXtls-ca, --PREFIXtls-cert, --PREFIXtls-key, --PREFIXtoken-file and
// --PREFIXtls-server-name (prefix e.g. "backend-" for a service's own client).
void AddChannelSecurityOptions(CLI::App* app, ChannelSecurity* security, const std::string& prefix = "");

// Reads the files; InvalidArgument when they are unreadable or a token is given without TLS
// (a bearer token never travels in clear).
absl::Status SetChannelSecurity(const ChannelSecurity& security);

}  // namespace tether::client
