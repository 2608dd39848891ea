#include "client/channel_security.h"

#include <mutex>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "client/pose_graph_client.h"
#include "common/io/file_io.h"

namespace tether::client {

namespace {

struct Loaded {
  bool tls = false;
  grpc::SslCredentialsOptions ssl;
  std::string token, server_name;
};

std::mutex& LoadedMutex() {
  static std::mutex m;
  return m;
}
Loaded& Current() {
  static Loaded loaded;
  return loaded;
}

}  // namespace

absl::Status SetChannelSecurity(const ChannelSecurity& security) {
  Loaded loaded;
  if (security.cert_file.empty() != security.key_file.empty()) {
    return absl::InvalidArgumentError("a client certificate needs its key, and a key its certificate");
  }
  if (!security.ca_file.empty()) {
    loaded.tls = true;
    auto ca = io::ReadFile(security.ca_file);
    if (!ca.ok()) return ca.status();
    loaded.ssl.pem_root_certs = *ca;
    if (!security.cert_file.empty()) {
      auto cert = io::ReadFile(security.cert_file);
      if (!cert.ok()) return cert.status();
      auto key = io::ReadFile(security.key_file);
      if (!key.ok()) return key.status();
      loaded.ssl.pem_cert_chain = *cert;
      loaded.ssl.pem_private_key = *key;
    }
  } else if (!security.cert_file.empty() || !security.token_file.empty()) {
    return absl::InvalidArgumentError("client certificates and tokens need TLS: give the server's CA (--tls-ca)");
  }
  if (!security.token_file.empty()) {
    auto text = io::ReadFile(security.token_file);
    if (!text.ok()) return text.status();
    std::string token = text->substr(0, text->find('\n'));
    absl::StripAsciiWhitespace(&token);
    if (token.empty()) return absl::InvalidArgumentError(absl::StrCat(security.token_file, ": no token on its first line"));
    loaded.token = token;
  }
  loaded.server_name = security.server_name;
  std::lock_guard<std::mutex> lock(LoadedMutex());
  Current() = std::move(loaded);
  return absl::OkStatus();
}

std::shared_ptr<grpc::ChannelCredentials> ChannelCredentials(grpc::ChannelArguments* args) {
  std::lock_guard<std::mutex> lock(LoadedMutex());
  const Loaded& l = Current();
  if (!l.tls) return grpc::InsecureChannelCredentials();
  if (!l.server_name.empty()) args->SetSslTargetNameOverride(l.server_name);
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::SslCredentials(l.ssl);
  if (!l.token.empty()) {
    credentials = grpc::CompositeChannelCredentials(credentials, grpc::AccessTokenCredentials(l.token));
  }
  return credentials;
}

}  // namespace tether::client
