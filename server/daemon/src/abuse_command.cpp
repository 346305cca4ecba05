/// `mozard abuse`: a bounded load generator against a running mozardd on loopback (issue 16,
/// docs/reliability.md). It sends N requests mixing valid ingest and reads with hostile ones
/// (malformed JSON, wrong types, huge numbers, oversized bodies and headers, bad tokens and
/// queries), while other threads hold idle connections, send bodies a byte at a time and open and
/// drop pose streams. It checks every answer (valid: 2xx, bad: the 4xx it must be), the daemon's
/// resident memory (/proc/PID/status VmRSS, sampled every 50 ms) against a bound, and the p99
/// latency of the valid requests; exit 0 when everything held, 1 otherwise.
///
/// Raw sockets rather than an HTTP client library: the point is to send what a client library
/// would not (a byte per second, a header of 64 KiB, a Content-Length that lies). The hostile
/// connections come from other loopback addresses (127.0.0.2...) so the per-client limits apply to
/// them and not to the valid client at 127.0.0.1.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "mozard/core/command.h"

namespace mozard::daemon {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

struct AbuseArgs {
  std::string url = "http://127.0.0.1:8750";
  std::string token;
  long long requests = 100000;  ///< requests of the two request loops (valid + bad) together
  int pid = 0;                  ///< the daemon's process (0: find it from the port)
  double max_rss_mib = 512;     ///< the bound of the daemon's resident memory
  double p99_ms = 10;           ///< the bound of the valid requests' p99 latency
  int idle_connections = 40;    ///< held open from 127.0.0.2 (beyond the limits: refused)
  int slow_bodies = 4;          ///< concurrent bodies sent a byte per `slow_interval_ms`
  int slow_interval_ms = 1000;
  unsigned seed = 1;
};

struct Limits {
  long long max_body_bytes = 0, max_json_bytes = 0, max_header_bytes = 0;
  int request_timeout_ms = 0, idle_timeout_ms = 0, max_connections = 0, per_client = 0;
  int max_streams = 0;
};

/// One HTTP answer as read off the socket.
struct Answer {
  int status = 0;  ///< 0: no answer (connection closed or timed out)
  std::string body;
  bool close = false;
};

int Connect(int port, const std::string& from, int timeout_ms = 5000) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  const int one = 1;
  ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  timeval tv{timeout_ms / 1000, (timeout_ms % 1000) * 1000};
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
  sockaddr_in local{};
  local.sin_family = AF_INET;
  ::inet_pton(AF_INET, from.c_str(), &local.sin_addr);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&local), sizeof(local)) != 0) {
    ::close(fd);
    return -1;
  }
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

/// False when the peer closed the connection (a keep-alive connection the daemon found idle):
/// a client then reconnects, as HTTP clients do.
bool StillOpen(int fd) {
  if (fd < 0) return false;
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, 0) <= 0) return true;
  char b;
  return ::recv(fd, &b, 1, MSG_PEEK | MSG_DONTWAIT) > 0;
}

bool SendAll(int fd, const std::string& data) {
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::send(fd, data.data() + done, data.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

/// Reads one response (Content-Length framed; the daemon's JSON answers all are). A persistent
/// buffer per connection keeps what belongs to the next response.
class Reader {
 public:
  explicit Reader(int fd) : fd_(fd) {}
  Answer Read(int timeout_ms) {
    Answer a;
    const auto until = Clock::now() + std::chrono::milliseconds(timeout_ms);
    size_t head_end;
    while ((head_end = buffer_.find("\r\n\r\n")) == std::string::npos) {
      if (!More(until)) return a;
    }
    const std::string head = buffer_.substr(0, head_end);
    if (head.compare(0, 9, "HTTP/1.1 ") != 0) return a;
    a.status = std::atoi(head.c_str() + 9);
    std::string lower = head;
    for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    a.close = lower.find("connection: close") != std::string::npos;
    size_t length = 0;
    const size_t cl = lower.find("content-length:");
    if (cl != std::string::npos) length = std::strtoull(lower.c_str() + cl + 15, nullptr, 10);
    while (buffer_.size() < head_end + 4 + length) {
      if (!More(until)) {
        a.status = 0;
        return a;
      }
    }
    a.body = buffer_.substr(head_end + 4, length);
    buffer_.erase(0, head_end + 4 + length);
    return a;
  }
  /// True when the peer closed the connection within `timeout_ms` (EOF or reset).
  bool ClosedWithin(int timeout_ms) {
    const auto until = Clock::now() + std::chrono::milliseconds(timeout_ms);
    while (Clock::now() < until) {
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, 100);
      if (r > 0) {
        char b[4096];
        const ssize_t n = ::recv(fd_, b, sizeof(b), 0);
        if (n <= 0) return true;
      }
    }
    return false;
  }

 private:
  bool More(Clock::time_point until) {
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()).count();
    if (ms <= 0) return false;
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(ms)) <= 0) return false;
    char b[65536];
    const ssize_t n = ::recv(fd_, b, sizeof(b), 0);
    if (n <= 0) return false;
    buffer_.append(b, static_cast<size_t>(n));
    return true;
  }
  int fd_;
  std::string buffer_;
};

std::string Request(const std::string& method, const std::string& target, const std::string& token,
                    const std::string& type, const std::string& body,
                    const std::string& extra_headers = "") {
  std::string r = method + " " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n";
  if (!token.empty()) r += "Authorization: Bearer " + token + "\r\n";
  if (!type.empty()) r += "Content-Type: " + type + "\r\n";
  if (method == "POST") r += "Content-Length: " + std::to_string(body.size()) + "\r\n";
  return r + extra_headers + "\r\n" + body;
}

long long ResidentKib(int pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.compare(0, 6, "VmRSS:") == 0) return std::atoll(line.c_str() + 6);
  }
  return -1;  // the process is gone
}

/// Shared tallies; a failure is recorded with its first few messages.
struct Tally {
  std::mutex mutex;
  std::vector<double> valid_ms;
  std::map<std::string, long long> count;  ///< by kind
  std::vector<std::string> failures;
  long long failure_count = 0;
  void Count(const std::string& kind, long long n = 1) {
    std::lock_guard<std::mutex> lock(mutex);
    count[kind] += n;
  }
  void Fail(const std::string& what) {
    std::lock_guard<std::mutex> lock(mutex);
    if (failures.size() < 20) failures.push_back(what);
    ++failure_count;
  }
};

class Abuser {
 public:
  Abuser(const AbuseArgs& args, int port, const Limits& limits)
      : args_(args), port_(port), limits_(limits), rng_(args.seed) {}

  /// The valid client: one keep-alive connection from 127.0.0.1, odometry ingest with increasing
  /// stamps, with a GET of the pose or the health now and then. Every answer must be 2xx.
  void ValidLoop(long long n, std::int64_t stamp0) {
    int fd = Connect(port_, "127.0.0.1");
    auto reader = std::make_unique<Reader>(fd);
    std::vector<double> ms;
    ms.reserve(static_cast<size_t>(n));
    for (long long i = 0; i < n && !stop_; ++i) {
      std::string req;
      if (i % 10 == 9) {
        req = Request("GET", i % 20 == 9 ? "/v1/pose" : "/healthz", "", "", "");
      } else {
        const std::int64_t stamp = stamp0 + (i + 1) * 100000;  // 10 kHz: a run spans seconds of stamps
        req = Request("POST", "/v1/ingest/odometry", args_.token, "application/json",
                      "{\"stamp_ns\": " + std::to_string(stamp) +
                          ", \"linear_velocity_B\": [1.0, 0, 0], \"angular_velocity_B\": [0, 0, 0.01]}");
      }
      if (!StillOpen(fd)) {
        if (fd >= 0) ::close(fd);
        fd = Connect(port_, "127.0.0.1");
        reader = std::make_unique<Reader>(fd);
      }
      const auto t0 = Clock::now();
      if (fd < 0 || !SendAll(fd, req)) {
        tally_.Fail("valid: cannot send on the keep-alive connection");
        break;
      }
      const Answer a = reader->Read(30000);
      ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      if (a.status < 200 || a.status >= 300) {
        tally_.Fail("valid request " + std::to_string(i) + " answered " + std::to_string(a.status) +
                    " " + a.body.substr(0, 200));
        if (a.status == 0 || a.close) {
          ::close(fd);
          fd = Connect(port_, "127.0.0.1");
          reader = std::make_unique<Reader>(fd);
        }
      }
    }
    if (fd >= 0) ::close(fd);
    std::lock_guard<std::mutex> lock(tally_.mutex);
    tally_.valid_ms.insert(tally_.valid_ms.end(), ms.begin(), ms.end());
  }

  /// Bad requests, each with the status it must get. Most go over one keep-alive connection
  /// from 127.0.0.3 (the daemon answers and keeps it); those that close the connection
  /// (oversized, lying Content-Length, huge headers) open their own.
  void BadLoop(long long n) {
    const std::string from = "127.0.0.3";
    int fd = Connect(port_, from);
    auto reader = std::make_unique<Reader>(fd);
    const std::string big_json = "{\"stamp_ns\": 1, \"pad\": \"" +
                                 std::string(static_cast<size_t>(limits_.max_json_bytes) + 10, 'x') + "\"}";
    for (long long i = 0; i < n && !stop_; ++i) {
      const int kind = static_cast<int>(i % 18);
      std::string req, name;
      int want = 400;
      bool own_connection = false;
      const std::string odo = "/v1/ingest/odometry";
      switch (kind) {
        case 0: name = "malformed json"; req = Request("POST", odo, args_.token, "application/json", "{\"stamp_ns\": 12,"); break;
        case 1: name = "wrong type"; req = Request("POST", odo, args_.token, "application/json", "{\"stamp_ns\": \"soon\", \"linear_velocity_B\": [1,0,0], \"angular_velocity_B\": [0,0,0]}"); break;
        case 2: name = "huge number"; req = Request("POST", odo, args_.token, "application/json", "{\"stamp_ns\": 1, \"linear_velocity_B\": [1e400, 0, 0], \"angular_velocity_B\": [0,0,0]}"); break;
        case 3: name = "huge stamp"; req = Request("POST", odo, args_.token, "application/json", "{\"stamp_ns\": 123456789012345678901234567890, \"linear_velocity_B\": [1,0,0], \"angular_velocity_B\": [0,0,0]}"); break;
        case 4: name = "not an object"; req = Request("POST", "/v1/ingest/gnss", args_.token, "application/json", "[1, 2, 3]"); break;
        case 5: name = "unknown field"; req = Request("POST", odo, args_.token, "application/json", "{\"stamp_ns\": 5, \"linear_velocity_B\": [1,0,0], \"angular_velocity_B\": [0,0,0], \"x\": 1}"); break;
        case 6: name = "wrong token"; want = 401; req = Request("POST", odo, "not-the-token", "application/json", "{}"); break;
        case 7: name = "unknown endpoint"; want = 404; req = Request("GET", "/v1/nothing/here", "", "", ""); break;
        case 8: name = "bad query"; req = Request("GET", "/v1/map/curbs?x=1&y=nan&radius=5", "", "", ""); break;
        case 9: name = "wrong media type"; want = 415; req = Request("POST", odo, args_.token, "text/plain", "{}"); break;
        case 10: name = "NaN cloud"; {
            std::string cloud(16, '\0');
            const float nan = std::numeric_limits<float>::quiet_NaN();
            std::memcpy(&cloud[0], &nan, 4);
            req = Request("POST", "/v1/ingest/lidar?stamp_ns=7", args_.token, "application/octet-stream", cloud);
          } break;
        case 11: name = "truncated cloud"; req = Request("POST", "/v1/ingest/lidar?stamp_ns=7", args_.token, "application/octet-stream", std::string(17, '\1')); break;
        case 12: name = "oversized json"; want = 413; own_connection = true; req = Request("POST", odo, args_.token, "application/json", big_json); break;
        case 13: name = "lying content-length"; want = 413; own_connection = true;
          req = "POST /v1/ingest/lidar?stamp_ns=9 HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + args_.token +
                "\r\nContent-Type: application/octet-stream\r\nContent-Length: 99999999999\r\n\r\n0123";
          break;
        case 14: name = "huge headers"; want = 431; own_connection = true;
          req = "GET /healthz HTTP/1.1\r\nHost: x\r\n";
          for (int h = 0; h * 100 < limits_.max_header_bytes + 1000; ++h) req += "X-Pad-" + std::to_string(h) + ": " + std::string(90, 'p') + "\r\n";
          req += "\r\n";
          break;
        case 16: name = "chunked body"; want = 411; own_connection = true;
          req = "POST " + odo + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + args_.token +
                "\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n10\r\n{\"stamp_ns\": 1, \r\n";
          break;
        case 17: name = "post without length"; want = 411; own_connection = true;
          req = "POST " + odo + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + args_.token +
                "\r\nContent-Type: application/json\r\n\r\n{\"stamp_ns\": 1}";
          break;
        default: name = "bad content-length"; want = 400; own_connection = true;
          req = "POST " + odo + " HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: -5\r\n\r\n";
          break;
      }
      if (!own_connection && !StillOpen(fd)) {
        if (fd >= 0) ::close(fd);
        fd = Connect(port_, from);
        reader = std::make_unique<Reader>(fd);
      }
      int cfd = fd;
      std::unique_ptr<Reader> own;
      Reader* r = reader.get();
      if (own_connection) {
        cfd = Connect(port_, "127.0.0." + std::to_string(10 + i % 50));
        own = std::make_unique<Reader>(cfd);
        r = own.get();
      }
      // A refused request may close before the whole request is sent: send what it takes.
      const bool sent = cfd >= 0 && SendAll(cfd, req);
      const Answer a = r->Read(30000);
      if (a.status != want) {
        if (!(own_connection && a.status == 0 && !sent)) {
          tally_.Fail(name + ": wanted " + std::to_string(want) + ", got " + std::to_string(a.status) +
                      " " + a.body.substr(0, 200));
        }
      }
      tally_.Count(name);
      if (own_connection) {
        if (cfd >= 0) ::close(cfd);
      } else if (a.status == 0 || a.close) {
        ::close(fd);
        fd = Connect(port_, from);
        reader = std::make_unique<Reader>(fd);
      }
    }
    if (fd >= 0) ::close(fd);
  }

  /// Idle connections from 127.0.0.2: the first max_connections_per_client are admitted and
  /// closed by the daemon after its idle timeout; the others are refused at once with 429 (or 503
  /// when the daemon is full). Repeats until stopped.
  void IdleLoop() {
    while (!stop_ && args_.idle_connections > 0) {
      std::vector<int> fds;
      for (int i = 0; i < args_.idle_connections; ++i) fds.push_back(Connect(port_, "127.0.0.2"));
      // Refused ones have their answer (429, or 503 when the daemon is full) and are closed at
      // once; the admitted ones see EOF without an answer after the idle timeout.
      int refused = 0, closed = 0;
      // Admitted connections may wait for a thread first (the idle timer starts when served).
      const int within_ms = 2 * limits_.idle_timeout_ms + 10000;
      const auto until = Clock::now() + std::chrono::milliseconds(within_ms);
      for (int fd : fds) {
        if (fd < 0) continue;
        std::string got;
        bool eof = false, reset = false;
        while (!eof && Clock::now() < until) {
          pollfd p{fd, POLLIN, 0};
          if (::poll(&p, 1, 100) <= 0) continue;
          char b[4096];
          const ssize_t n = ::recv(fd, b, sizeof(b), 0);
          if (n < 0 && errno == ECONNRESET) reset = true;
          if (n <= 0) eof = true;
          else got.append(b, static_cast<size_t>(n));
        }
        if (eof) ++closed;
        // A refusal the client had no time to read may arrive as a reset.
        if (reset || got.find(" 429 ") != std::string::npos || got.find(" 503 ") != std::string::npos) {
          ++refused;
        } else if (!got.empty()) {
          tally_.Fail("idle connection answered " + got.substr(0, 100));
        }
        ::close(fd);
      }
      if (closed < args_.idle_connections) {
        tally_.Fail("idle connections: " + std::to_string(args_.idle_connections - closed) +
                    " still open " + std::to_string(within_ms) +
                    " ms after opening (idle timeout " + std::to_string(limits_.idle_timeout_ms) + " ms)");
      }
      tally_.Count("idle connections");
      tally_.Count("idle connections refused", refused);
    }
  }

  /// Before any other load (no connection waits for a thread, so admitted ones stay open): from
  /// one address, per_client + 4 connections; exactly the last 4 must be refused with 429.
  void PerClientCheck() {
    std::vector<int> fds;
    for (int i = 0; i < limits_.per_client + 4; ++i) {
      fds.push_back(Connect(port_, "127.0.0.9"));
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    int refused = 0;
    for (size_t i = 0; i < fds.size(); ++i) {
      Reader r(fds[i]);  // the admitted ones get no answer: do not wait long for them
      const Answer a = r.Read(i + 4 >= fds.size() ? 2000 : 20);
      if (a.status == 429) ++refused;
    }
    for (int fd : fds) ::close(fd);
    if (refused != 4) {
      tally_.Fail("per-client limit: " + std::to_string(refused) + " of " +
                  std::to_string(limits_.per_client + 4) + " connections refused, wanted 4");
    }
    tally_.Count("per-client refusals", refused);
  }

  /// Bodies (and, every other time, headers) sent a byte per interval: the daemon must answer
  /// 408 within its request timeout (plus a second) and close.
  void SlowLoop(int index) {
    const std::string from = "127.0.0." + std::to_string(100 + index);
    for (int round = 0; !stop_; ++round) {
      const int fd = Connect(port_, from);
      if (fd < 0) {
        tally_.Fail("slow body: cannot connect");
        return;
      }
      const bool headers = round % 2 == 1;
      std::string head = "POST /v1/ingest/odometry HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " +
                         args_.token + "\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n";
      std::string slow = headers ? head : std::string(1000, ' ');
      if (!headers) SendAll(fd, head);
      const auto t0 = Clock::now();
      Reader r(fd);
      Answer a;
      for (size_t i = 0; i < slow.size() && !stop_; ++i) {
        if (::send(fd, &slow[i], 1, MSG_NOSIGNAL) != 1) break;
        a = r.Read(args_.slow_interval_ms);
        if (a.status != 0) break;
      }
      const double s = std::chrono::duration<double>(Clock::now() - t0).count();
      if (stop_ && a.status == 0) {
        ::close(fd);
        return;
      }
      if (a.status != 408) {
        tally_.Fail(std::string(headers ? "slow headers" : "slow body") + ": wanted 408, got " +
                    std::to_string(a.status) + " after " + std::to_string(s) + " s");
      } else if (s > limits_.request_timeout_ms / 1000.0 + 1.5) {
        tally_.Fail("slow body cut only after " + std::to_string(s) + " s");
      }
      tally_.Count(headers ? "slow headers" : "slow body");
      ++slow_rounds_;
      ::close(fd);
    }
  }

  /// Pose streams opened, read a moment and dropped; more than max_streams at once get 503.
  void StreamLoop() {
    std::mt19937 rng(args_.seed + 7);
    while (!stop_) {
      std::vector<int> fds;
      const int n = limits_.max_streams + 2;
      for (int i = 0; i < n; ++i) {
        const int fd = Connect(port_, "127.0.0.4");
        if (fd >= 0) SendAll(fd, Request("GET", "/v1/pose/stream", "", "", ""));
        fds.push_back(fd);
      }
      int streaming = 0;
      for (int fd : fds) {
        if (fd < 0) continue;
        pollfd p{fd, POLLIN, 0};
        if (::poll(&p, 1, 3000) > 0) {
          char b[512];
          const ssize_t got = ::recv(fd, b, sizeof(b) - 1, 0);
          if (got > 0) {
            b[got] = '\0';
            if (std::strstr(b, "200 OK") || std::strstr(b, " 200 ")) ++streaming;
          }
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100 + rng() % 400));
      for (int fd : fds) if (fd >= 0) ::close(fd);  // dropped without a goodbye
      if (streaming > limits_.max_streams) {
        tally_.Fail("pose streams: " + std::to_string(streaming) + " open at once (max_streams " +
                    std::to_string(limits_.max_streams) + ")");
      }
      tally_.Count("pose streams opened");
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }

  std::atomic<bool> stop_{false};
  std::atomic<int> slow_rounds_{0};  ///< slow bodies/headers answered (counted in the tally)
  Tally tally_;

 private:
  AbuseArgs args_;
  int port_;
  Limits limits_;
  std::mt19937 rng_;
};

int PortOf(const std::string& url) {
  const size_t colon = url.rfind(':');
  return colon == std::string::npos ? 0 : std::atoi(url.c_str() + colon + 1);
}

bool ReadLimits(int port, Limits* limits, std::string* error) {
  const int fd = Connect(port, "127.0.0.1");
  if (fd < 0) return *error = "cannot connect to 127.0.0.1:" + std::to_string(port), false;
  SendAll(fd, Request("GET", "/v1/status", "", "", ""));
  Reader r(fd);
  const Answer a = r.Read(10000);
  ::close(fd);
  const json body = json::parse(a.body, nullptr, false);
  if (a.status != 200 || !body.is_object() || !body.contains("limits")) {
    return *error = "GET /v1/status: no limits in the answer (status " + std::to_string(a.status) + ")", false;
  }
  const json& l = body["limits"];
  limits->max_body_bytes = l.value("max_body_bytes", 0ll);
  limits->max_json_bytes = l.value("max_json_bytes", 0ll);
  limits->max_header_bytes = l.value("max_header_bytes", 0ll);
  limits->request_timeout_ms = l.value("request_timeout_ms", 0);
  limits->idle_timeout_ms = l.value("idle_timeout_ms", 0);
  limits->max_connections = l.value("max_connections", 0);
  limits->per_client = l.value("max_connections_per_client", 0);
  limits->max_streams = l.value("max_streams", 0);
  return true;
}

/// The pid of the process listening on `port` (from /proc/net/tcp and the fds in /proc/*/fd).
int FindListener(int port) {
  std::ifstream tcp("/proc/net/tcp");
  std::string line, inode;
  std::getline(tcp, line);
  char want[16];
  std::snprintf(want, sizeof(want), ":%04X", port);
  while (std::getline(tcp, line)) {
    std::istringstream in(line);
    std::string sl, local, remote, st, q, tr, retr, uid, timeout, ino;
    in >> sl >> local >> remote >> st >> q >> tr >> retr >> uid >> timeout >> ino;
    if (st == "0A" && local.size() >= 5 && local.substr(local.size() - 5) == want) inode = ino;
  }
  if (inode.empty()) return 0;
  const std::string target = "socket:[" + inode + "]";
  for (const auto& proc : std::filesystem::directory_iterator("/proc")) {
    const std::string name = proc.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::error_code ec;
    for (const auto& fd : std::filesystem::directory_iterator(proc.path() / "fd", ec)) {
      std::error_code ec2;
      if (std::filesystem::read_symlink(fd.path(), ec2).string() == target) return std::atoi(name.c_str());
    }
  }
  return 0;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

int RunAbuse(const AbuseArgs& args) {
  const int port = PortOf(args.url);
  if (args.url.rfind("http://127.0.0.1:", 0) != 0 || port <= 0) {
    std::fprintf(stderr, "mozard abuse: --url must be http://127.0.0.1:PORT (loopback only), got '%s'\n",
                 args.url.c_str());
    return cli::kExitUsage;
  }
  Limits limits;
  std::string error;
  if (!ReadLimits(port, &limits, &error)) {
    std::fprintf(stderr, "mozard abuse: %s\n", error.c_str());
    return cli::kExitFailed;
  }
  const int pid = args.pid > 0 ? args.pid : FindListener(port);
  if (pid <= 0 || ResidentKib(pid) < 0) {
    std::fprintf(stderr, "mozard abuse: cannot find the daemon's process (give --pid)\n");
    return cli::kExitFailed;
  }
  std::printf("mozard abuse: %lld requests against pid %d (limits: header %lld B, JSON %lld B, "
              "body %lld B, request %d ms, idle %d ms, connections %d, per client %d, streams %d)\n",
              args.requests, pid, limits.max_header_bytes, limits.max_json_bytes,
              limits.max_body_bytes, limits.request_timeout_ms, limits.idle_timeout_ms,
              limits.max_connections, limits.per_client, limits.max_streams);
  std::fflush(stdout);

  Abuser abuser(args, port, limits);
  const long long rss0 = ResidentKib(pid);
  std::atomic<long long> rss_max{rss0};
  std::atomic<bool> sampling{true};
  std::thread sampler([&] {
    while (sampling) {
      const long long kib = ResidentKib(pid);
      if (kib < 0) {
        abuser.tally_.Fail("the daemon's process is gone (crashed?)");
        abuser.stop_ = true;
        return;
      }
      rss_max = std::max(rss_max.load(), kib);
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  });
  // The baseline: valid requests alone, before the abuse starts (the same machine, the same
  // load), so the figure under abuse has its reference beside it.
  const std::int64_t stamp_base = std::chrono::duration_cast<std::chrono::nanoseconds>(
                                      std::chrono::system_clock::now().time_since_epoch()).count();
  abuser.PerClientCheck();
  const long long baseline_n = std::min<long long>(args.requests / 10, 10000);
  abuser.ValidLoop(baseline_n, stamp_base);
  std::vector<double> baseline_ms;
  baseline_ms.swap(abuser.tally_.valid_ms);
  std::vector<std::thread> background;
  background.emplace_back([&] { abuser.IdleLoop(); });
  background.emplace_back([&] { abuser.StreamLoop(); });
  for (int i = 0; i < args.slow_bodies; ++i) background.emplace_back([&abuser, i] { abuser.SlowLoop(i); });

  // The valid stamps start after whatever the daemon has seen (the wall clock in ns).
  const std::int64_t stamp0 = stamp_base + (baseline_n + 10) * 100000;
  const auto t0 = Clock::now();
  const long long valid_n = args.requests / 2, bad_n = args.requests - valid_n;
  std::thread valid([&] { abuser.ValidLoop(valid_n, stamp0); });
  std::thread bad([&] { abuser.BadLoop(bad_n); });
  valid.join();
  bad.join();
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  // On a fast machine the requests can be done before the daemon's request timeout has cut one
  // slow body: give every slow loop the time for one full round (timeout + 3 s at most).
  const auto slow_deadline = Clock::now() + std::chrono::milliseconds(limits.request_timeout_ms + 3000);
  while (abuser.slow_rounds_ < args.slow_bodies && Clock::now() < slow_deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  abuser.stop_ = true;
  for (auto& t : background) t.join();
  sampling = false;
  sampler.join();

  const long long rss_end = ResidentKib(pid);
  if (rss_end < 0) abuser.tally_.Fail("the daemon's process is gone at the end (crashed?)");
  Tally& t = abuser.tally_;
  const double p50 = Percentile(t.valid_ms, 0.50), p99 = Percentile(t.valid_ms, 0.99);
  const double pmax = t.valid_ms.empty() ? 0 : *std::max_element(t.valid_ms.begin(), t.valid_ms.end());
  double load[3] = {0, 0, 0};
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf %lf %lf", &load[0], &load[1], &load[2]) != 3) load[0] = -1;
    std::fclose(f);
  }
  long long bad_total = 0;
  for (const auto& [kind, n] : t.count) bad_total += n;
  std::printf("requests: %zu valid + %lld others in %.1f s (%.0f/s)\n", t.valid_ms.size(), bad_total,
              wall, (static_cast<double>(t.valid_ms.size() + static_cast<size_t>(bad_total))) / wall);
  for (const auto& [kind, n] : t.count) std::printf("  %-22s %lld\n", kind.c_str(), n);
  const double base_p50 = Percentile(baseline_ms, 0.50), base_p99 = Percentile(baseline_ms, 0.99);
  // A machine loaded by others delays the valid requests with or without the abuse: the bound is
  // the stated one, or twice the baseline's p99 when the machine alone is slower than that.
  const double bound = std::max(args.p99_ms, 2 * base_p99);
  std::printf("valid latency under abuse: p50 %.3f ms, p99 %.3f ms, max %.3f ms; baseline (%zu "
              "valid requests alone, before): p50 %.3f ms, p99 %.3f ms; bound p99 %.1f ms\n",
              p50, p99, pmax, baseline_ms.size(), base_p50, base_p99, bound);
  std::printf("daemon VmRSS: %.1f MiB at start, %.1f MiB max, %.1f MiB at the end (bound %.0f MiB)\n",
              rss0 / 1024.0, rss_max / 1024.0, rss_end / 1024.0, args.max_rss_mib);
  std::printf("load average: %.2f %.2f %.2f\n", load[0], load[1], load[2]);
  if (p99 > bound) t.Fail("p99 latency of the valid requests " + std::to_string(p99) + " ms > " + std::to_string(args.p99_ms));
  if (rss_max / 1024.0 > args.max_rss_mib) t.Fail("daemon VmRSS " + std::to_string(rss_max / 1024.0) + " MiB > bound");
  if (t.valid_ms.size() < static_cast<size_t>(valid_n)) t.Fail("the valid client stopped early");
  for (const auto& f : t.failures) std::printf("FAIL: %s\n", f.c_str());
  std::printf("%s (%lld failures)\n", t.failure_count == 0 ? "PASS" : "FAIL", t.failure_count);
  return t.failure_count == 0 ? cli::kExitOk : cli::kExitFailed;
}

}  // namespace
}  // namespace mozard::daemon

MOZARD_COMMAND(abuse, "Load a running mozardd with valid and hostile requests; check its bounds",
               [](CLI::App& app) {
  auto args = std::make_shared<mozard::daemon::AbuseArgs>();
  app.add_option("--url", args->url, "Daemon URL, loopback only (default http://127.0.0.1:8750)");
  app.add_option("--token", args->token, "Bearer token (default: env MOZARD_TOKEN)");
  app.add_option("--requests", args->requests, "Requests of the valid and bad loops (default 100000)")
      ->check(CLI::Range(10ll, 100000000ll));
  app.add_option("--pid", args->pid, "The daemon's process id (default: the listener of the port)");
  app.add_option("--max-rss-mib", args->max_rss_mib, "Bound of the daemon's VmRSS (default 512)");
  app.add_option("--p99-ms", args->p99_ms, "Bound of the valid requests' p99 latency (default 10)");
  app.add_option("--idle-connections", args->idle_connections, "Idle connections held at once (default 40)")
      ->check(CLI::Range(0, 1000));
  app.add_option("--slow-bodies", args->slow_bodies, "Concurrent slow bodies (default 4)")
      ->check(CLI::Range(0, 50));
  app.add_option("--slow-interval-ms", args->slow_interval_ms, "Pause between slow bytes (default 1000)")
      ->check(CLI::Range(1, 10000));
  app.add_option("--seed", args->seed, "Random seed (default 1)");
  return [args]() {
    if (args->token.empty()) {
      if (const char* env = std::getenv("MOZARD_TOKEN")) args->token = env;
    }
    return mozard::daemon::RunAbuse(*args);
  };
});
