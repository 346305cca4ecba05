// A writer process SIGKILLed at random moments, many times: after every kill the map passes the
// integrity check (SQLite, R*Tree, completeness) and holds exactly the sessions that committed,
// each one complete with the content it was written with.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <random>
#include <sstream>

#include "test_util.h"

namespace mozard::mapdb {
namespace {

using test::TempDir;

constexpr int kVertices = 200;
constexpr int kLandmarks = 1200;
constexpr int kSplines = 300;
constexpr int kKeep = 6;  // the writer removes older sessions so the file stays small

/// The deterministic content of session k.
VisualLandmark LandmarkOf(int k, int i) {
  VisualLandmark l =
      test::Landmark(i * 0.25, (k % 40) * 5.0 + (i % 7), static_cast<std::uint8_t>(k));
  l.observation_count = 1 + i % 5;
  return l;
}

int NumberOf(const std::string& name) { return std::stoi(name.substr(1)); }

void Log(int fd, const std::string& line) {
  const std::string l = line + "\n";
  if (::write(fd, l.data(), l.size()) < 0) _exit(3);
}

/// The writer: adds sessions w<k>, w<k+1>, ... forever, removing old ones. Logs "B k" before a
/// session's transaction and "C k" after its commit returned.
[[noreturn]] void Writer(const std::string& path, const std::string& log_path) {
  const int fd = ::open(log_path.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0644);
  MapStore store;
  std::string error;
  if (fd < 0 || !store.Open(path, OpenMode::kReadWrite, &error)) _exit(2);
  std::vector<SessionRecord> sessions;
  if (!store.Sessions(&sessions, &error)) _exit(2);
  int k = 0;
  for (const auto& s : sessions) k = std::max(k, NumberOf(s.name) + 1);
  for (;; ++k) {
    Log(fd, "B " + std::to_string(k));
    SessionWriter w(&store);
    std::vector<VertexId> ids;
    if (!w.AddSession(test::Rec("w" + std::to_string(k)), test::Road(0, k % 40 * 5.0, 0, kVertices),
                      nullptr, &ids, &error)) {
      _exit(4);
    }
    for (int i = 0; i < kLandmarks; ++i) {
      VisualLandmark l = LandmarkOf(k, i);
      l.source_vertex = ids[static_cast<std::size_t>(i % kVertices)];
      w.AddLandmark(l);
    }
    for (int i = 0; i < kSplines; ++i) w.AddCurbSpline(test::Spline(i * 0.6, k % 40 * 5.0 + 3));
    if (!w.Commit(&error)) _exit(5);
    Log(fd, "C " + std::to_string(k));
    for (const auto& s : (store.Sessions(&sessions, &error), sessions)) {
      if (NumberOf(s.name) <= k - kKeep && !store.RemoveSession(s.id, &error)) _exit(6);
    }
  }
}

std::pair<char, int> LastLogLine(const std::string& log_path) {
  std::ifstream in(log_path);
  std::string line, last;
  while (std::getline(in, line)) {
    if (!line.empty()) last = line;
  }
  if (last.size() < 3) return {'-', -1};
  return {last[0], std::stoi(last.substr(2))};
}

TEST(KillTest, AWriterKilledAtRandomMomentsNeverLeavesAHalfWrittenSession) {
  TempDir dir;
  const std::string path = dir.File("kill.mzmap");
  const std::string log = dir.File("writer.log");
  {
    MapStore s;
    std::string error;
    ASSERT_TRUE(s.Create(path, {}, &error)) << error;
  }
  std::mt19937 rng(20190821);
  std::uniform_int_distribution<int> delay_us(5000, 120000);
  const int kKills = 40;
  int mid_transaction = 0, max_committed = -1;
  // On a loaded machine a session may take longer than the longest delay: stretch the delays
  // while kills make no progress, so the writer commits now and then.
  double stretch = 1.0;
  int previous = -1;
  for (int kill = 0; kill < kKills; ++kill) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) Writer(path, log);
    ::usleep(static_cast<useconds_t>(delay_us(rng) * stretch));
    ::kill(pid, SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFSIGNALED(status)) << "the writer stopped by itself with " << WEXITSTATUS(status);

    const auto [state, k] = LastLogLine(log);
    MapStore store;
    std::string error;
    ASSERT_TRUE(store.Open(path, OpenMode::kReadOnly, &error))
        << "after kill " << kill << ": " << error;
    CheckReport report;
    ASSERT_TRUE(store.Check(&report, &error)) << error;
    ASSERT_TRUE(report.ok) << "after kill " << kill << ": " << report.problems.front();
    std::vector<SessionRecord> sessions;
    ASSERT_TRUE(store.Sessions(&sessions, &error));
    bool has_k = false;
    for (const auto& s : sessions) {
      const int n = NumberOf(s.name);
      has_k = has_k || n == k;
      EXPECT_EQ(s.vertex_count, kVertices);
      EXPECT_EQ(s.element_count, kLandmarks + kSplines);
      QueryResult r;
      ASSERT_TRUE(store.SessionElements(s.id, {layers::kLandmarks}, &r, &error));
      ASSERT_EQ(r.landmarks.size(), static_cast<std::size_t>(kLandmarks)) << s.name;
      std::sort(r.landmarks.begin(), r.landmarks.end(),
                [](const auto& a, const auto& b) { return a.id < b.id; });
      for (int i = 0; i < kLandmarks; i += 97) {
        const VisualLandmark e = LandmarkOf(n, i);
        const auto& got = r.landmarks[static_cast<std::size_t>(i)];
        ASSERT_EQ(got.position, e.position) << s.name << " landmark " << i;
        ASSERT_EQ(got.descriptors, e.descriptors);
        ASSERT_EQ(got.observation_count, e.observation_count);
      }
      std::vector<MapVertex> v;
      ASSERT_TRUE(store.SessionVertices(s.id, &v, &error));
      ASSERT_EQ(v.size(), static_cast<std::size_t>(kVertices));
    }
    // A commit that returned is durable; a transaction in flight is all or nothing (checked above).
    if (state == 'C') {
      EXPECT_TRUE(has_k) << "session w" << k << " committed but is missing after kill " << kill;
      max_committed = std::max(max_committed, k);
    } else if (state == 'B') {
      ++mid_transaction;
    }
    stretch = k == previous ? std::min(stretch * 1.5, 30.0) : std::max(1.0, stretch * 0.8);
    previous = k;
  }
  std::printf("[ kill test ] %d kills, %d during a session's transaction, %d sessions committed\n",
              kKills, mid_transaction, max_committed + 1);
  EXPECT_GE(mid_transaction, kKills / 4);  // the kills really hit transactions
  EXPECT_GT(max_committed, 3);             // and the writer made progress between them
}

}  // namespace
}  // namespace mozard::mapdb
