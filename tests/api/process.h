#pragma once
// Starts real binaries for API tests: a child process with its stdout on a pipe.

#include <fcntl.h>
#include <poll.h>
#include <sys/prctl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

namespace tether::testing {

class ChildProcess {
 public:
  explicit ChildProcess(const std::vector<std::string>& argv) {
    int out[2];
    if (pipe(out) != 0) return;
    pid_ = fork();
    if (pid_ == 0) {
      // Die with the test, even when it aborts, so no server outlives it holding pipes open.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      dup2(out[1], STDOUT_FILENO);
      close(out[0]);
      close(out[1]);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
    close(out[1]);
    stdout_fd_ = out[0];
  }
  ~ChildProcess() {
    if (pid_ > 0 && !exited_) {
      kill(pid_, SIGKILL);
      Wait();
    }
    if (stdout_fd_ >= 0) close(stdout_fd_);
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  // Reads stdout until a line starting with `prefix` appears; returns the rest of that line.
  std::string WaitForLine(const std::string& prefix, double timeout_s = 20.0) {
    return WaitFor([&](const std::string& line) { return line.rfind(prefix, 0) == 0; }, prefix.size(), timeout_s);
  }
  // The first line of stdout that contains `text`, whole; empty after `timeout_s`.
  std::string WaitForLineContaining(const std::string& text, double timeout_s = 20.0) {
    return WaitFor([&](const std::string& line) { return line.find(text) != std::string::npos; }, 0, timeout_s);
  }

  void Signal(int signal_number) { kill(pid_, signal_number); }

  // Waits for the child to exit; returns its exit status (128 + signal if killed), or -1 on a
  // timeout.
  int Wait(double timeout_s = 30.0) {
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::milliseconds(int(timeout_s * 1000));
    while (std::chrono::steady_clock::now() < deadline) {
      int status = 0;
      const pid_t r = waitpid(pid_, &status, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      usleep(10000);
    }
    return -1;
  }

  bool started() const { return pid_ > 0; }

 private:
  // Reads stdout until a line satisfies `match`; returns it from character `skip` on.
  template <typename Match>
  std::string WaitFor(Match match, size_t skip, double timeout_s) {
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::milliseconds(int(timeout_s * 1000));
    while (std::chrono::steady_clock::now() < deadline) {
      size_t newline;
      while ((newline = buffer_.find('\n')) != std::string::npos) {
        const std::string line = buffer_.substr(0, newline);
        buffer_.erase(0, newline + 1);
        if (match(line)) return line.substr(skip);
      }
      pollfd p{stdout_fd_, POLLIN, 0};
      if (poll(&p, 1, 100) > 0) {
        char chunk[4096];
        const ssize_t n = read(stdout_fd_, chunk, sizeof chunk);
        if (n <= 0) return "";
        buffer_.append(chunk, static_cast<size_t>(n));
      }
    }
    return "";
  }

  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  bool exited_ = false;
  std::string buffer_;
};

// Runs a command to completion; returns its exit code and captures stdout and stderr.
inline int RunCommand(const std::string& command, std::string* output) {
  const std::string wrapped = command + " 2>&1";
  FILE* pipe = popen(wrapped.c_str(), "r");
  if (!pipe) return -1;
  char chunk[4096];
  size_t n;
  output->clear();
  while ((n = fread(chunk, 1, sizeof chunk, pipe)) > 0) output->append(chunk, n);
  const int status = pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

#if defined(TETHER_SERVER_BINARY) && defined(TETHER_FRONTEND_BINARY)
// A tether-server and a tether-frontend on free loopback ports, stores under `dir`; the
// addresses are empty when one did not start.
struct Services {
  std::unique_ptr<ChildProcess> backend, frontend;
  std::string backend_address, frontend_address;
};
inline Services StartServices(const std::string& dir) {
  Services s;
  s.backend = std::make_unique<ChildProcess>(
      std::vector<std::string>{TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir + "/backend"});
  s.backend_address = s.backend->WaitForLine("listening on ");
  if (s.backend_address.empty()) return s;
  s.frontend = std::make_unique<ChildProcess>(std::vector<std::string>{
      TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend", s.backend_address, "--data-dir", dir + "/frontend"});
  s.frontend_address = s.frontend->WaitForLine("listening on ");
  return s;
}
#endif

}  // namespace tether::testing
