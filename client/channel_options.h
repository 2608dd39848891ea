#pragma once
// The command-line options that say how a process's clients reach the services (TLS files, a
// bearer token). Kept apart from channel_security.h, which applies them to gRPC, so that the
// `tether` tool can accept them without linking gRPC (see sibling_tool.h).

#include <string>

#include <CLI/CLI.hpp>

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

// The top-level options of the tether tools: --server (TETHER_SERVER; default 127.0.0.1:50051)
// and the channel security options.
void AddServerOptions(CLI::App* app, std::string* server, ChannelSecurity* security);

}  // namespace tether::client
