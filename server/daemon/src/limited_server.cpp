#include "limited_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include <nlohmann/json.hpp>

namespace mozard::daemon {
namespace {

using Clock = std::chrono::steady_clock;

// httplib's accept loop hands each accepted socket to TaskQueue::enqueue as a closure that calls
// process_and_close_socket(sock). The Admission queue runs that closure at once, in the accept
// thread, with this flag set: process_and_close_socket then only hands the socket to Admit (the
// limits are checked at accept time, before a connection waits for a thread).
thread_local bool tls_admitting = false;

std::string PeerAddress(int sock, int* port) {
  sockaddr_storage addr{};
  socklen_t len = sizeof(addr);
  char text[INET6_ADDRSTRLEN] = "?";
  *port = 0;
  if (::getpeername(sock, reinterpret_cast<sockaddr*>(&addr), &len) != 0) return text;
  if (addr.ss_family == AF_INET) {
    const auto* a = reinterpret_cast<const sockaddr_in*>(&addr);
    ::inet_ntop(AF_INET, &a->sin_addr, text, sizeof(text));
    *port = ntohs(a->sin_port);
  } else if (addr.ss_family == AF_INET6) {
    const auto* a = reinterpret_cast<const sockaddr_in6*>(&addr);
    ::inet_ntop(AF_INET6, &a->sin6_addr, text, sizeof(text));
    *port = ntohs(a->sin6_port);
  }
  return text;
}

std::string LocalAddress(int sock, int* port) {
  sockaddr_storage addr{};
  socklen_t len = sizeof(addr);
  char text[INET6_ADDRSTRLEN] = "?";
  *port = 0;
  if (::getsockname(sock, reinterpret_cast<sockaddr*>(&addr), &len) != 0) return text;
  if (addr.ss_family == AF_INET) {
    const auto* a = reinterpret_cast<const sockaddr_in*>(&addr);
    ::inet_ntop(AF_INET, &a->sin_addr, text, sizeof(text));
    *port = ntohs(a->sin_port);
  } else if (addr.ss_family == AF_INET6) {
    const auto* a = reinterpret_cast<const sockaddr_in6*>(&addr);
    ::inet_ntop(AF_INET6, &a->sin6_addr, text, sizeof(text));
    *port = ntohs(a->sin6_port);
  }
  return text;
}

const char* ReasonOf(int status) {
  switch (status) {
    case 408: return "Request Timeout";
    case 429: return "Too Many Requests";
    case 431: return "Request Header Fields Too Large";
    default: return "Service Unavailable";
  }
}

const char* CodeOf(int status) {
  switch (status) {
    case 408: return "request_timeout";
    case 429: return "too_many_requests";
    case 431: return "header_too_large";
    default: return "unavailable";
  }
}

/// The response of a refusal the HTTP layer makes itself (no request was parsed), same JSON shape
/// as every other answer, and the connection closes.
std::string RefusalText(int status, const std::string& message) {
  const std::string body =
      nlohmann::json{{"code", CodeOf(status)}, {"message", message}}.dump();
  return "HTTP/1.1 " + std::to_string(status) + " " + ReasonOf(status) +
         "\r\nContent-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) +
         "\r\nConnection: close\r\n\r\n" + body;
}

/// Sends without blocking (a refused client gets what fits in its socket buffer, a few hundred
/// bytes always fit) and closes.
void RefuseAndClose(int sock, int status, const std::string& message) {
  const std::string text = RefusalText(status, message);
  [[maybe_unused]] ssize_t n = ::send(sock, text.data(), text.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  ::shutdown(sock, SHUT_RDWR);
  ::close(sock);
}

/// How long an idle connection keeps its thread while other connections wait for one.
constexpr int kContendedIdleMs = 500;

int MillisecondsUntil(Clock::time_point t) {
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(t - Clock::now()).count();
  return static_cast<int>(std::clamp<long long>(ms, 0, 1 << 30));
}

/// After an answer that did not read the request to its end (413 from the Content-Length, 431,
/// 408): the client may still be sending. Closing with unread data makes the kernel send a
/// reset, and the client then loses the answer (and gets SIGPIPE on its next write). So, as web
/// servers do ("lingering close"): stop writing, then read and discard what still comes, for at
/// most kLingerMs and kLingerBytes, then close.
constexpr int kLingerMs = 1000;
constexpr long long kLingerBytes = 128ll << 20;

void LingeringClose(int sock) {
  ::shutdown(sock, SHUT_WR);
  const Clock::time_point until = Clock::now() + std::chrono::milliseconds(kLingerMs);
  char sink[16384];
  long long drained = 0;
  while (drained < kLingerBytes) {
    pollfd p{sock, POLLIN, 0};
    const int wait = MillisecondsUntil(until);
    if (wait <= 0 || ::poll(&p, 1, wait) <= 0) break;
    const ssize_t n = ::recv(sock, sink, sizeof(sink), MSG_DONTWAIT);
    if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
    if (n <= 0) break;  // the client closed: done
    drained += n;
  }
}

}  // namespace

/// One connection: an httplib::Stream over the socket that counts the bytes of a request's line
/// and headers (up to the blank line) as httplib consumes them, and holds a deadline for the whole
/// request. A limit hit answers 431 or 408 itself, closes, and makes httplib's own answer a no-op.
class LimitedServer::Connection final : public httplib::Stream {
 public:
  Connection(socket_t sock, const ConnectionLimits& limits, LimitCounters* counters)
      : sock_(sock), limits_(limits), counters_(counters) {}

  /// Waits for the next request (or for the server to stop). False: idle too long, closed, or
  /// stopping.
  /// While other connections wait for a thread (`waiting` > 0), an idle connection gives its
  /// thread up after kContendedIdleMs instead of the idle timeout: idle connections cannot starve
  /// the ones that have requests to make.
  bool WaitForRequest(const std::atomic<socket_t>& server_socket, const std::atomic<int>& waiting) {
    if (pos_ < len_) return true;  // a pipelined request is buffered already
    const Clock::time_point since = Clock::now();
    const Clock::time_point until = since + std::chrono::milliseconds(limits_.idle_timeout_ms);
    const Clock::time_point contended =
        since + std::chrono::milliseconds(std::min(limits_.idle_timeout_ms, kContendedIdleMs));
    while (server_socket != INVALID_SOCKET) {
      const int wait = std::min(50, MillisecondsUntil(until));
      pollfd p{sock_, POLLIN, 0};
      const int r = ::poll(&p, 1, wait);
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return false;
      if (r > 0) return true;  // data, or the peer closed (the read sees it)
      const Clock::time_point now = Clock::now();
      if (now >= until || (now >= contended && waiting > 0)) {
        counters_->idle_closed++;
        return false;
      }
    }
    return false;
  }

  void BeginRequest() {
    deadline_ = Clock::now() + std::chrono::milliseconds(limits_.request_timeout_ms);
    in_header_ = true;
    header_bytes_ = 0;
    tail_ = 0;
    wrote_ = false;
  }

  bool refused() const { return refused_; }
  bool close_requested() const { return close_requested_; }
  void RequestClose() { close_requested_ = true; }

  bool is_readable() const override {
    if (pos_ < len_) return true;
    pollfd p{sock_, POLLIN, 0};
    return ::poll(&p, 1, std::min(limits_.request_timeout_ms, MillisecondsUntil(deadline_))) > 0;
  }

  bool is_writable() const override {
    if (refused_) return false;
    pollfd p{sock_, POLLOUT, 0};
    const int r = ::poll(&p, 1, limits_.write_timeout_ms);
    return r > 0 && (p.revents & (POLLERR | POLLHUP)) == 0;
  }

  ssize_t read(char* ptr, size_t size) override {
    if (refused_) return -1;
    if (pos_ == len_ && !Fill()) return -1;
    if (pos_ == len_) return 0;  // the peer closed
    size_t n = std::min(size, len_ - pos_);
    if (in_header_) {
      // Count what httplib takes of the request line and headers, up to the blank line.
      for (size_t i = 0; i < n; ++i) {
        tail_ = (tail_ << 8) | static_cast<unsigned char>(buffer_[pos_ + i]);
        if (++header_bytes_ > limits_.max_header_bytes) {
          counters_->header_too_large++;
          Refuse(431, "the request line and headers exceed " +
                          std::to_string(limits_.max_header_bytes) +
                          " bytes (daemon.max_header_bytes)");
          return -1;
        }
        if ((tail_ & 0xffffffffu) == 0x0d0a0d0au) {
          in_header_ = false;
          n = i + 1;
          break;
        }
      }
    }
    std::memcpy(ptr, buffer_ + pos_, n);
    pos_ += n;
    return static_cast<ssize_t>(n);
  }

  ssize_t write(const char* ptr, size_t size) override {
    if (refused_) return static_cast<ssize_t>(size);  // the client has its answer already
    wrote_ = true;
    size_t done = 0;
    while (done < size) {
      const ssize_t n = ::send(sock_, ptr + done, size - done, MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n > 0) {
        done += static_cast<size_t>(n);
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
        pollfd p{sock_, POLLOUT, 0};
        if (::poll(&p, 1, limits_.write_timeout_ms) > 0 && (p.revents & POLLOUT)) continue;
      }
      return done > 0 ? static_cast<ssize_t>(done) : -1;
    }
    return static_cast<ssize_t>(done);
  }

  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    ip = PeerAddress(sock_, &port);
  }
  void get_local_ip_and_port(std::string& ip, int& port) const override {
    ip = LocalAddress(sock_, &port);
  }
  socket_t socket() const override { return sock_; }

 private:
  /// Reads what the socket has, waiting at most until the request's deadline.
  bool Fill() {
    for (;;) {
      if (Clock::now() >= deadline_) return TimedOut();
      pollfd p{sock_, POLLIN, 0};
      const int r = ::poll(&p, 1, MillisecondsUntil(deadline_));
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return false;
      if (r == 0) return TimedOut();
      const ssize_t n = ::recv(sock_, buffer_, sizeof(buffer_), 0);
      if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
      if (n < 0) return false;
      pos_ = 0;
      len_ = static_cast<size_t>(n);
      return true;  // n == 0: the peer closed, read() returns 0
    }
  }

  bool TimedOut() {
    counters_->request_timeout++;
    Refuse(408, std::string("the request did not arrive within ") +
                    std::to_string(limits_.request_timeout_ms) +
                    " ms (daemon.request_timeout_ms)" +
                    (in_header_ ? ": its headers were incomplete" : ": its body was incomplete"));
    return false;
  }

  void Refuse(int status, const std::string& message) {
    refused_ = true;
    if (wrote_) return;  // a response is under way: just stop
    const std::string text = RefusalText(status, message);
    [[maybe_unused]] ssize_t n = ::send(sock_, text.data(), text.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  }

  socket_t sock_;
  const ConnectionLimits& limits_;
  LimitCounters* counters_;
  char buffer_[4096];
  size_t pos_ = 0, len_ = 0;
  Clock::time_point deadline_ = Clock::now();
  bool in_header_ = true;
  long long header_bytes_ = 0;
  std::uint32_t tail_ = 0;
  bool wrote_ = false;
  bool refused_ = false;
  bool close_requested_ = false;
};

namespace {
thread_local LimitedServer::Connection* tls_connection = nullptr;
thread_local socket_t tls_admitted = INVALID_SOCKET;
}  // namespace

/// The task queue of httplib's accept loop: admits (or refuses) each socket at once and starts
/// the workers that serve them.
class LimitedServer::Admission final : public httplib::TaskQueue {
 public:
  explicit Admission(LimitedServer* server) : server_(server) {
    for (int i = 0; i < server_->limits_.threads; ++i) {
      server_->workers_.emplace_back([this] { server_->WorkerLoop(); });
    }
  }
  void enqueue(std::function<void()> fn) override {
    tls_admitting = true;
    tls_admitted = INVALID_SOCKET;
    fn();  // calls process_and_close_socket(sock), which records the socket
    tls_admitting = false;
    if (tls_admitted != INVALID_SOCKET) server_->Admit(tls_admitted);
  }
  void shutdown() override { server_->Shutdown(); }

 private:
  LimitedServer* server_;
};

LimitedServer::LimitedServer(const ConnectionLimits& limits) : limits_(limits) {
  new_task_queue = [this] {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      shutting_down_ = false;
    }
    return new Admission(this);
  };
  // httplib's own read timeouts are unused (Connection reads); these two go into its Keep-Alive
  // response header.
  set_keep_alive_max_count(1000000);
  set_keep_alive_timeout(std::max(1, limits_.idle_timeout_ms / 1000));
}

LimitedServer::~LimitedServer() { Shutdown(); }

void LimitedServer::CloseAfterResponse() {
  if (tls_connection) tls_connection->RequestClose();
}

bool LimitedServer::process_and_close_socket(socket_t sock) {
  if (tls_admitting) {
    tls_admitted = sock;
    return true;
  }
  Serve(sock);
  return true;
}

void LimitedServer::Admit(socket_t sock) {
  int port = 0;
  const std::string peer = PeerAddress(sock, &port);
  std::unique_lock<std::mutex> lock(mutex_);
  if (shutting_down_) {
    lock.unlock();
    RefuseAndClose(sock, 503, "shutting down");
    return;
  }
  if (connections_ >= limits_.max_connections) {
    lock.unlock();
    counters_.refused_total++;
    RefuseAndClose(sock, 503, "too many connections (daemon.max_connections = " +
                                  std::to_string(limits_.max_connections) + ")");
    return;
  }
  int& mine = per_client_[peer];
  if (mine >= limits_.max_connections_per_client) {
    if (mine == 0) per_client_.erase(peer);
    lock.unlock();
    counters_.refused_per_client++;
    RefuseAndClose(sock, 429, "too many connections from " + peer +
                                  " (daemon.max_connections_per_client = " +
                                  std::to_string(limits_.max_connections_per_client) + ")");
    return;
  }
  ++mine;
  ++connections_;
  waiting_.emplace_back(sock, peer);
  waiting_count_ = static_cast<int>(waiting_.size());
  wake_.notify_one();
}

void LimitedServer::WorkerLoop() {
  for (;;) {
    std::pair<socket_t, std::string> next;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait(lock, [this] { return shutting_down_ || !waiting_.empty(); });
      if (waiting_.empty()) return;  // shutting down and nothing left
      next = std::move(waiting_.front());
      waiting_.pop_front();
      waiting_count_ = static_cast<int>(waiting_.size());
    }
    if (svr_sock_ == INVALID_SOCKET) {
      RefuseAndClose(next.first, 503, "shutting down");
    } else {
      Serve(next.first);
    }
    std::lock_guard<std::mutex> lock(mutex_);
    --connections_;
    if (--per_client_[next.second] <= 0) per_client_.erase(next.second);
  }
}

void LimitedServer::Serve(socket_t sock) {
  const int one = 1;  // many small requests per second on one connection: no Nagle delay
  ::setsockopt(sock, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  Connection connection(sock, limits_, &counters_);
  tls_connection = &connection;
  while (connection.WaitForRequest(svr_sock_, waiting_count_)) {
    connection.BeginRequest();
    bool closed = false;
    const bool ok = process_request(connection, /*close_connection=*/false, closed, nullptr);
    if (!ok || closed || connection.refused() || connection.close_requested()) break;
  }
  tls_connection = nullptr;
  if (connection.refused() || connection.close_requested()) LingeringClose(sock);
  ::shutdown(sock, SHUT_RDWR);
  ::close(sock);
}

void LimitedServer::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutting_down_ = true;
  }
  wake_.notify_all();
  for (auto& t : workers_) {
    if (t.joinable()) t.join();
  }
  workers_.clear();
}

}  // namespace mozard::daemon
