// A writer process SIGKILLed at random moments, many times: after every kill the map passes the
// integrity check (SQLite, R*Tree, completeness) and holds exactly the sessions that committed,
// each one complete with the content it was written with. The writer adds sessions, removes old
// ones and vacuums now and then, so kills land in each of them; a second test kills a schema
// migration. The number of kills: MOZARD_KILLS (default 30 and 20, the CI run; the long run of
// docs/reliability.md sets 1000).
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "pg_server.h"
#include "test_util.h"
#include "v2_map.h"

namespace mozard::mapdb {
namespace {

using test::TempDir;

/// The writer's session and how long it runs before a kill. MOZARD_KILL_SESSION=small (the
/// 1000-kill run of docs/reliability.md) makes a kill cycle cheap: a session of a tenth of the
/// size, three kept, delays scaled to the shorter transactions, so kills still land in each of
/// add, remove and vacuum.
struct WriterShape {
  int vertices = 200;
  int landmarks = 1200;
  int splines = 300;
  int keep = 6;  ///< the writer removes older sessions so the file stays small
  int vacuum_every = 4;  ///< sessions between vacuums
  int min_delay_us = 5000, max_delay_us = 120000;
};

WriterShape Shape() {
  const char* v = std::getenv("MOZARD_KILL_SESSION");
  WriterShape s;
  if (v && std::string(v) == "small") {
    s.vertices = 20, s.landmarks = 120, s.splines = 30, s.keep = 3, s.vacuum_every = 2;
    s.min_delay_us = 1000, s.max_delay_us = 25000;
  }
  return s;
}

const WriterShape kShape = Shape();
const int kVertices = kShape.vertices;
const int kLandmarks = kShape.landmarks;
const int kSplines = kShape.splines;
const int kKeep = kShape.keep;

/// The deterministic content of session k.
VisualLandmark LandmarkOf(int k, int i) {
  VisualLandmark l =
      test::Landmark(i * 0.25, (k % 40) * 5.0 + (i % 7), static_cast<std::uint8_t>(k));
  l.observation_count = 1 + i % 5;
  return l;
}

int NumberOf(const std::string& name) { return std::stoi(name.substr(1)); }

/// MOZARD_KILLS when set (the long run), else `fallback`.
int Kills(int fallback) {
  const char* v = std::getenv("MOZARD_KILLS");
  return v && std::atoi(v) > 0 ? std::atoi(v) : fallback;
}

void Log(int fd, const std::string& line) {
  const std::string l = line + "\n";
  if (::write(fd, l.data(), l.size()) < 0) _exit(3);
}

/// The writer: adds sessions w<k>, w<k+1>, ... forever, removing old ones and vacuuming after
/// every fourth session. Logs "B k" before a session's transaction and "C k" after its commit
/// returned, "R j" / "r j" around the removal of session j, "V k" / "v k" around a vacuum.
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
      if (NumberOf(s.name) > k - kKeep) continue;
      Log(fd, "R " + std::to_string(NumberOf(s.name)));
      if (!store.RemoveSession(s.id, &error)) _exit(6);
      Log(fd, "r " + std::to_string(NumberOf(s.name)));
    }
    if (k % kShape.vacuum_every == kShape.vacuum_every - 1) {
      Log(fd, "V " + std::to_string(k));
      if (!store.Vacuum(&error)) _exit(7);
      Log(fd, "v " + std::to_string(k));
    }
  }
}

/// What the writer's log says: the last line, the newest committed session and the sessions
/// whose removal returned.
struct WriterLog {
  char state = '-';
  int k = -1;
  int committed = -1;
  std::set<int> committed_all;  ///< every "C k"
  std::set<int> removing;       ///< every "R j": j may be gone
  std::set<int> removed;        ///< every "r j": j must be gone
};

WriterLog ReadLog(const std::string& log_path) {
  std::ifstream in(log_path);
  WriterLog log;
  std::string line;
  while (std::getline(in, line)) {
    if (line.size() < 3) continue;  // a line cut by the kill (the write is one call: never)
    log.state = line[0];
    log.k = std::stoi(line.substr(2));
    if (log.state == 'C') log.committed = log.k, log.committed_all.insert(log.k);
    if (log.state == 'R') log.removing.insert(log.k);
    if (log.state == 'r') log.removed.insert(log.k);
  }
  return log;
}

/// The kill test on an SQLite file and on a database of the tests' PostgreSQL server (a killed
/// client: the server rolls its transaction back).
class KillOnBackends : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (GetParam() == "postgresql" && !test::PgTestServer::Get().ok()) {
      GTEST_SKIP() << test::PgTestServer::Get().skip_reason();
    }
  }
};
INSTANTIATE_TEST_SUITE_P(Backends, KillOnBackends, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

TEST_P(KillOnBackends, AWriterKilledAtRandomMomentsNeverLeavesAHalfWrittenSession) {
  TempDir dir;
  const std::string path = GetParam() == "postgresql" ? test::PgTestServer::Get().NewDatabase()
                                                      : dir.File("kill.mzmap");
  const std::string log = dir.File("writer.log");
  {
    MapStore s;
    std::string error;
    ASSERT_TRUE(s.Create(path, {}, &error)) << error;
  }
  std::mt19937 rng(20190821);
  std::uniform_int_distribution<int> delay_us(kShape.min_delay_us, kShape.max_delay_us);
  const auto started = std::chrono::steady_clock::now();
  const int kKills = Kills(30);
  std::map<char, int> kills_in;  // by the writer's last log line: B add, R remove, V vacuum
  int max_committed = -1;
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

    const WriterLog w = ReadLog(log);
    MapStore store;
    std::string error;
    ASSERT_TRUE(store.Open(path, OpenMode::kReadOnly, &error))
        << "after kill " << kill << ": " << error;
    CheckReport report;
    ASSERT_TRUE(store.Check(&report, &error)) << error;
    ASSERT_TRUE(report.ok) << "after kill " << kill << ": " << report.problems.front();
    std::vector<SessionRecord> sessions;
    ASSERT_TRUE(store.Sessions(&sessions, &error));
    for (const auto& s : sessions) {
      const int n = NumberOf(s.name);
      ASSERT_EQ(w.removed.count(n), 0u) << s.name << " was removed but is back after kill " << kill;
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
    // A commit that returned is durable (every committed session not being removed is there);
    // a transaction in flight is all or nothing (checked above).
    for (int j : w.committed_all) {
      if (w.removing.count(j)) continue;
      EXPECT_TRUE(std::any_of(sessions.begin(), sessions.end(),
                              [&](const SessionRecord& s) { return NumberOf(s.name) == j; }))
          << "session w" << j << " committed but is missing after kill " << kill;
    }
    max_committed = std::max(max_committed, w.committed);
    ++kills_in[w.state];
    stretch = w.committed == previous ? std::min(stretch * 1.5, 30.0) : std::max(1.0, stretch * 0.8);
    previous = w.committed;
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  std::printf("[ kill test, %s ] %d kills (sessions of %d vertices, %d landmarks, %d splines): %d "
              "during a session's transaction, %d during a removal, %d during a vacuum, %d "
              "between them; %d sessions committed; %.1f s, %.0f ms per kill\n",
              GetParam().c_str(), kKills, kVertices, kLandmarks, kSplines, kills_in['B'], kills_in['R'],
              kills_in['V'], kKills - kills_in['B'] - kills_in['R'] - kills_in['V'], max_committed + 1,
              seconds, 1000.0 * seconds / kKills);
  EXPECT_GE(kills_in['B'], kKills / 4);  // the kills really hit transactions
  EXPECT_GT(max_committed, 3);           // and the writer made progress between them
}

// ---- torn files ----------------------------------------------------------------------------------

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

/// Adds session w<k> with the kill test's content (smaller), committed.
void AddSmallSession(MapStore* store, int k) {
  SessionWriter w(store);
  std::vector<VertexId> ids;
  std::string error;
  ASSERT_TRUE(w.AddSession(test::Rec("w" + std::to_string(k)), test::Road(0, k * 5.0, 0, 20),
                           nullptr, &ids, &error))
      << error;
  for (int i = 0; i < 60; ++i) {
    VisualLandmark l = LandmarkOf(k, i);
    l.source_vertex = ids[static_cast<std::size_t>(i % 20)];
    w.AddLandmark(l);
  }
  for (int i = 0; i < 20; ++i) w.AddCurbSpline(test::Spline(i * 0.6, k * 5.0 + 3));
  ASSERT_TRUE(w.Commit(&error)) << error;
}

/// The map at `path` opens (read-write: WAL recovery) or is refused with a message; when it
/// opens, Check runs. Returns the session numbers when it opened and passed the check, else -1s.
struct Opened {
  bool opened = false, check_ok = false;
  std::string error;
  std::set<int> sessions;
};

Opened OpenAndCheck(const std::string& path) {
  Opened o;
  MapStore store;
  o.opened = store.Open(path, OpenMode::kReadWrite, &o.error);
  if (!o.opened) return o;
  CheckReport report;
  o.check_ok = store.Check(&report, &o.error) && report.ok;
  if (!o.check_ok && o.error.empty() && !report.problems.empty()) o.error = report.problems.front();
  std::vector<SessionRecord> sessions;
  if (o.check_ok && store.Sessions(&sessions, &o.error)) {
    for (const auto& s : sessions) o.sessions.insert(NumberOf(s.name));
  }
  return o;
}

// The write-ahead log cut (a crash while the log was being appended) or its tail overwritten with
// garbage (a torn sector), at many offsets inside the frames of the last transaction: SQLite's
// frame checksums drop the torn transaction, so the map opens, passes the check, keeps every
// earlier commit, and holds the last session completely or not at all (completely only when the
// cut keeps its whole log).
TEST(TornFileTest, AWalCutOrTornInsideATransactionLosesOnlyThatTransaction) {
  TempDir dir;
  const std::string path = dir.File("torn.mzmap");
  std::string wal_before, wal_after, db_bytes;
  {
    MapStore store;
    std::string error;
    ASSERT_TRUE(store.Create(path, {}, &error)) << error;
    AddSmallSession(&store, 0);
    AddSmallSession(&store, 1);
    wal_before = ReadBytes(path + "-wal");
    AddSmallSession(&store, 2);
    // Copied while the connection is open: closing the last connection checkpoints the log.
    wal_after = ReadBytes(path + "-wal");
    db_bytes = ReadBytes(path);
  }
  ASSERT_GT(wal_after.size(), wal_before.size());
  ASSERT_EQ(wal_after.compare(0, wal_before.size(), wal_before), 0) << "the log was restarted";
  std::mt19937 rng(42);
  std::uniform_int_distribution<std::size_t> cut(wal_before.size(), wal_after.size());
  int cuts = 0, complete = 0;
  for (int i = 0; i < 60; ++i) {
    const std::size_t at = i == 0 ? wal_after.size() : i == 1 ? wal_before.size() : cut(rng);
    const bool garbage = i % 2 == 1 && at < wal_after.size();
    std::string wal = wal_after.substr(0, at);
    if (garbage) {
      for (std::size_t j = at; j < std::min(wal_after.size(), at + 4096); ++j) {
        wal.push_back(static_cast<char>(rng()));
      }
    }
    const std::string copy = dir.File("copy" + std::to_string(i) + ".mzmap");
    WriteBytes(copy, db_bytes);
    WriteBytes(copy + "-wal", wal);
    const Opened o = OpenAndCheck(copy);
    ASSERT_TRUE(o.opened) << "cut at " << at << ": " << o.error;
    ASSERT_TRUE(o.check_ok) << "cut at " << at << ": " << o.error;
    ASSERT_TRUE(o.sessions.count(0) && o.sessions.count(1)) << "a commit before the cut was lost";
    if (at == wal_after.size()) {
      ASSERT_TRUE(o.sessions.count(2)) << "the whole log was there";
    }
    complete += static_cast<int>(o.sessions.count(2));
    ++cuts;
  }
  std::printf("[ torn file ] %d cuts of the log inside the last transaction: the map opened and "
              "passed the check every time; the last session was complete in %d, absent in the "
              "others\n", cuts, complete);
}

// The database file cut short (a copy that stopped, a full disk): it opens and the check finds
// the damage, or it is refused with a message; it never crashes and never passes the check
// while pages are missing.
TEST(TornFileTest, ATruncatedDatabaseIsRefusedOrFailsTheCheck) {
  TempDir dir;
  const std::string path = dir.File("whole.mzmap");
  {
    MapStore store;
    std::string error;
    ASSERT_TRUE(store.Create(path, {}, &error)) << error;
    for (int k = 0; k < 3; ++k) AddSmallSession(&store, k);
    ASSERT_TRUE(store.Vacuum(&error)) << error;  // everything in the main file
  }
  const std::string bytes = ReadBytes(path);
  std::mt19937 rng(7);
  std::uniform_int_distribution<std::size_t> cut(1, bytes.size() - 1);
  int refused = 0, failed_check = 0;
  for (int i = 0; i < 40; ++i) {
    // Page boundaries, inside the header, and anywhere.
    const std::size_t at = i < 8 ? std::size_t{4096} * static_cast<std::size_t>(i)
                          : i < 12 ? std::size_t{16} << (i - 8) : cut(rng);
    if (at >= bytes.size()) continue;
    const std::string copy = dir.File("cut" + std::to_string(i) + ".mzmap");
    WriteBytes(copy, bytes.substr(0, at));
    const Opened o = OpenAndCheck(copy);
    EXPECT_FALSE(o.opened && o.check_ok) << "a map cut at byte " << at << " of " << bytes.size()
                                         << " passed the check";
    EXPECT_FALSE(o.error.empty()) << "cut at " << at << ": no message";
    refused += !o.opened;
    failed_check += o.opened;
  }
  std::printf("[ torn file ] a database cut short: refused at open %d times, opened and failed "
              "the check %d times\n", refused, failed_check);
}

// The database and its log copied by a plain file copy while a writer adds, removes and vacuums
// (not SQLite's backup API): each copy opens and passes the check, or is refused or fails the
// check with a message; never a crash. The original is intact afterwards.
TEST(TornFileTest, FilesCopiedWhileAWriterWritesOpenOrAreRefused) {
  TempDir dir;
  const std::string path = dir.File("live.mzmap");
  const std::string log = dir.File("writer.log");
  {
    MapStore s;
    std::string error;
    ASSERT_TRUE(s.Create(path, {}, &error)) << error;
  }
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) Writer(path, log);
  int good = 0, bad = 0;
  const int kCopies = 12;
  for (int i = 0; i < kCopies; ++i) {
    ::usleep(20000);
    const std::string copy = dir.File("hot" + std::to_string(i) + ".mzmap");
    const std::string db = ReadBytes(path), wal = ReadBytes(path + "-wal");
    WriteBytes(copy, db);
    if (!wal.empty()) WriteBytes(copy + "-wal", wal);
    const Opened o = OpenAndCheck(copy);
    if (o.opened && o.check_ok) {
      ++good;
    } else {
      EXPECT_FALSE(o.error.empty()) << "copy " << i << " refused without a message";
      ++bad;
    }
  }
  ::kill(pid, SIGKILL);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  const Opened original = OpenAndCheck(path);
  ASSERT_TRUE(original.opened && original.check_ok) << original.error;
  std::printf("[ torn file ] %d hot copies: %d opened and passed the check, %d refused or failed "
              "it with a message\n", kCopies, good, bad);
}

/// The elements of test::WriteVersion2Map's map, as the migration must keep them.
struct V2Content {
  CurbSpline spline = test::Spline(1, 2);
  CurbPoints points;
  VisualLandmark landmark = test::Landmark(3, 4);
  GenericElement generic;
  V2Content() {
    points.points = {Eigen::Vector3f(1, 1, 0), Eigen::Vector3f(2, 1, 0)};
    generic.layer = "poles";
    generic.box_min = {5, 5, 0};
    generic.box_max = {5.5, 5.5, 3};
    generic.data = {1, 2, 3};
  }
};

// A schema migration (v2 -> v3, in one transaction of the opening connection) killed at random
// moments: the file is then either still version 2 or completely version 3, and opening it
// read-write (migrating what was rolled back) gives a map that passes the check and holds every
// element. The delays span the migration's measured duration, so kills land inside it.
TEST(KillTest, AMigrationKilledAtRandomMomentsLeavesTheOldOrTheNewSchema) {
  TempDir dir;
  const std::string original = dir.File("v2.mzmap");
  const std::string path = dir.File("migrating.mzmap");
  const V2Content c;
  test::WriteVersion2Map(original, c.spline, c.points, c.landmark, c.generic);
  auto migrate_in_child = [&]() -> pid_t {
    const pid_t pid = ::fork();
    if (pid == 0) {
      MapStore store;
      std::string error;
      _exit(store.Open(path, OpenMode::kReadWrite, &error) ? 0 : 2);
    }
    return pid;
  };
  // How long a whole migration takes here (fork, open, migrate, exit).
  double migration_us = 0;
  for (int i = 0; i < 3; ++i) {
    std::filesystem::copy_file(original, path, std::filesystem::copy_options::overwrite_existing);
    const auto t0 = std::chrono::steady_clock::now();
    const pid_t pid = migrate_in_child();
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    migration_us = std::max(migration_us, std::chrono::duration<double, std::micro>(
                                              std::chrono::steady_clock::now() - t0).count());
  }
  std::mt19937 rng(20261221);
  std::uniform_real_distribution<double> delay(0.0, 1.2 * migration_us);
  const int kKills = Kills(20);
  int killed = 0, still_v2 = 0;
  for (int kill = 0; kill < kKills; ++kill) {
    for (const char* suffix : {"", "-wal", "-shm", "-journal"}) std::filesystem::remove(path + suffix);
    std::filesystem::copy_file(original, path);
    const pid_t pid = migrate_in_child();
    ASSERT_GE(pid, 0);
    ::usleep(static_cast<useconds_t>(delay(rng)));
    ::kill(pid, SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    if (WIFSIGNALED(status)) ++killed;
    std::string error;
    {
      // Read-only: refused exactly when the migration did not commit (still version 2, or its
      // rollback journal left for a read-write open to roll back), with a message that says so.
      MapStore store;
      if (!store.Open(path, OpenMode::kReadOnly, &error)) {
        ASSERT_TRUE(error.find("needs a migration") != std::string::npos ||
                    error.find("open the map read-write once to roll it back") != std::string::npos)
            << error;
        ++still_v2;
      }
    }
    MapStore store;
    ASSERT_TRUE(store.Open(path, OpenMode::kReadWrite, &error)) << "after kill " << kill << ": " << error;
    ASSERT_EQ(store.info().schema_version, 3);
    CheckReport report;
    ASSERT_TRUE(store.Check(&report, &error)) << error;
    ASSERT_TRUE(report.ok) << "after kill " << kill << ": " << report.problems.front();
    QueryResult r;
    ASSERT_TRUE(store.Query({{0, 0, 100}, {}, {}}, &r, &error)) << error;
    ASSERT_EQ(r.curb_splines.size(), 1u);
    ASSERT_EQ(r.curb_points.size(), 1u);
    ASSERT_EQ(r.landmarks.size(), 1u);
    ASSERT_EQ(r.generic.size(), 1u);
    EXPECT_EQ(r.landmarks[0].descriptors, c.landmark.descriptors);
    EXPECT_EQ(r.generic[0].data, c.generic.data);
  }
  std::printf("[ kill test ] %d kills of a migration (%.1f ms each): %d killed before it ended, "
              "%d left version 2\n",
              kKills, migration_us / 1000, killed, still_v2);
  EXPECT_GT(still_v2, 0);  // kills landed before the migration committed
}

}  // namespace
}  // namespace mozard::mapdb
