#pragma once
/// \file httplib::Server with the daemon's connection limits (docs/api.md, "Limits"): how many
/// connections in all and per client address, how many bytes of request line and headers, how
/// long a whole request may take to arrive, how long a keep-alive connection may stay idle.
/// cpp-httplib (Debian's, compiled) bounds none of these itself: its header reader grows a line
/// until it sees a newline, keeps any number of header lines, and its read timeout is per read, so
/// a body sent a byte per second never ends. Included only by http_api.cpp (it pulls httplib in).

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

// Last, and without its DNS macros: <arpa/nameser_compat.h> (pulled in by httplib) defines T_MB.
#include <httplib.h>
#undef T_MB

namespace mozard::daemon {

struct ConnectionLimits {
  int threads = 16;                      ///< connections served at once
  int max_connections = 64;              ///< served + waiting for a thread; more: 503 at accept
  int max_connections_per_client = 12;   ///< per peer address (served + waiting); more: 429
  int max_header_bytes = 16384;          ///< request line + headers; more: 431
  int request_timeout_ms = 10000;        ///< from a request's first byte to its last; then 408
  int idle_timeout_ms = 10000;           ///< a keep-alive connection without a request: closed
  int write_timeout_ms = 10000;          ///< a response the client does not read: dropped
};

/// Counters of what the limits refused (for tests and the log).
struct LimitCounters {
  std::atomic<long long> refused_total{0};       ///< 503 at accept
  std::atomic<long long> refused_per_client{0};  ///< 429 at accept
  std::atomic<long long> header_too_large{0};    ///< 431
  std::atomic<long long> request_timeout{0};     ///< 408
  std::atomic<long long> idle_closed{0};         ///< keep-alive connections closed when idle
};

class LimitedServer : public httplib::Server {
 public:
  explicit LimitedServer(const ConnectionLimits& limits);
  ~LimitedServer() override;

  const LimitCounters& counters() const { return counters_; }
  const ConnectionLimits& limits() const { return limits_; }

  /// From a handler (any thread serving a request): this connection closes after the response
  /// (the request's body was not read, e.g. refused by its Content-Length).
  static void CloseAfterResponse();

  class Connection;  // the httplib::Stream over one socket, with the limits (in the .cpp)

 private:
  class Admission;  // the TaskQueue httplib hands accepted sockets to

  // httplib's accept loop calls this (through the Admission queue's capture); see the .cpp.
  bool process_and_close_socket(socket_t sock) override;
  void Admit(socket_t sock);
  void Serve(socket_t sock);
  void WorkerLoop();
  void Shutdown();

  ConnectionLimits limits_;
  LimitCounters counters_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::pair<socket_t, std::string>> waiting_;  ///< socket, peer address
  std::map<std::string, int> per_client_;                  ///< served + waiting, by address
  std::atomic<int> waiting_count_{0};                      ///< waiting_.size(), read unlocked
  int connections_ = 0;                                    ///< served + waiting
  bool shutting_down_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace mozard::daemon
