#include "client/channel_options.h"

#include <cctype>

namespace tether::client {

void AddChannelSecurityOptions(CLI::App* app, ChannelSecurity* security, const std::string& prefix) {
  // Each option may also come from the environment (--backend-tls-ca: TETHER_BACKEND_TLS_CA),
  // so that a container's health check or a Kubernetes pod is configured without a command line.
  const auto option = [&](const std::string& name, std::string* value, const std::string& help) {
    std::string env = "TETHER_" + prefix + name;
    for (char& c : env) c = c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    return app->add_option("--" + prefix + name, *value, help)->envname(env);
  };
  option("tls-ca", &security->ca_file, "connect with TLS, trusting this CA (PEM)")->check(CLI::ExistingFile);
  option("tls-cert", &security->cert_file, "client certificate for mutual TLS (PEM)")->check(CLI::ExistingFile);
  option("tls-key", &security->key_file, "its private key (PEM)")->check(CLI::ExistingFile);
  option("token-file", &security->token_file, "bearer token (first line of the file); needs TLS")
      ->check(CLI::ExistingFile);
  option("tls-server-name", &security->server_name,
         "name the server's certificate must carry, when not the host connected to");
}

void AddServerOptions(CLI::App* app, std::string* server, ChannelSecurity* security) {
  *server = "127.0.0.1:50051";
  app->add_option("--server", *server, "tether-server HOST:PORT, or the servers of map shards 0..N-1 as A,B,...")
      ->envname("TETHER_SERVER");
  AddChannelSecurityOptions(app, security);
}

}  // namespace tether::client
