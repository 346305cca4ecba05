#pragma once
// A PostgreSQL server of the tests' own: initdb in a temporary folder, pg_ctl start on a free
// loopback port (as the `postgres` system user when the tests run as root, since the server
// refuses to run as root), PostGIS in template1 so every database made for a test has it,
// stopped and removed when the process ends. Tests that need it skip with the reason when the
// server binaries or PostGIS are not installed.
#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <libpq-fe.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

namespace mozard::mapdb::test {

class PgTestServer {
 public:
  static constexpr const char* kBin = "/usr/lib/postgresql/15/bin";
  static constexpr const char* kPassword = "mozard-test-secret";
  static constexpr const char* kUser = "mozard";

  /// The process's server, started on first use.
  static PgTestServer& Get() {
    static PgTestServer server;
    return server;
  }

  bool ok() const { return skip_reason_.empty(); }
  /// Why the server is not there (binaries absent, or why it did not start).
  const std::string& skip_reason() const { return skip_reason_; }
  int port() const { return port_; }

  /// The URL of a database as user `user` with `password` (defaults: the test user's).
  std::string Url(const std::string& database, const std::string& password = kPassword) const {
    return "postgresql://" + std::string(kUser) + ":" + password + "@127.0.0.1:" +
           std::to_string(port_) + "/" + database;
  }

  /// A new, empty database (with PostGIS) for one test; "" with ADD_FAILURE on failure.
  std::string NewDatabase() {
    const std::string name = "t" + std::to_string(next_database_++);
    std::string why;
    if (!Exec(Url("postgres"), "CREATE DATABASE " + name, &why)) {
      ADD_FAILURE() << "creating database " << name << ": " << why;
      return "";
    }
    return Url(name);
  }

  /// Runs SQL on a database; false with the server's message.
  static bool Exec(const std::string& url, const std::string& sql, std::string* why) {
    PGconn* c = PQconnectdb(url.c_str());
    bool ok = PQstatus(c) == CONNECTION_OK;
    if (ok) {
      PGresult* r = PQexec(c, sql.c_str());
      const ExecStatusType s = PQresultStatus(r);
      ok = s == PGRES_COMMAND_OK || s == PGRES_TUPLES_OK;
      PQclear(r);
    }
    if (!ok && why) *why = PQerrorMessage(c);
    PQfinish(c);
    return ok;
  }

  ~PgTestServer() {
    if (started_) Run(Ctl() + " -D " + data_ + " -m immediate -w stop");
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }

 private:
  PgTestServer() { Start(); }

  void Start() {
    namespace fs = std::filesystem;
    if (!fs::exists(std::string(kBin) + "/initdb") || !fs::exists(std::string(kBin) + "/pg_ctl")) {
      skip_reason_ = std::string("PostgreSQL server binaries not found in ") + kBin +
                     " (install postgresql-15 and postgresql-15-postgis-3: scripts/setup.sh)";
      return;
    }
    if (!fs::exists("/usr/share/postgresql/15/extension/postgis.control")) {
      skip_reason_ = "PostGIS is not installed (apt-get install postgresql-15-postgis-3)";
      return;
    }
    char tmpl[] = "/tmp/mozard_pg_XXXXXX";
    if (!mkdtemp(tmpl)) {
      skip_reason_ = "cannot make a temporary folder";
      return;
    }
    dir_ = tmpl;
    data_ = dir_ + "/data";
    if (geteuid() == 0) {
      // The server refuses to run as root: run it as the postgres system user.
      const passwd* pw = getpwnam("postgres");
      if (!pw || chown(dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0) {
        skip_reason_ = "running as root and there is no postgres system user to run the server";
        return;
      }
      as_user_ = "runuser -u postgres -- ";
    }
    {
      std::ofstream(dir_ + "/pw") << kPassword << "\n";
      if (geteuid() == 0) {
        const passwd* pw = getpwnam("postgres");
        if (chown((dir_ + "/pw").c_str(), pw->pw_uid, pw->pw_gid) != 0) {
          skip_reason_ = "cannot hand the password file to the postgres user";
          return;
        }
      }
    }
    port_ = FreePort();
    if (!Run(as_user_ + kBin + "/initdb -D " + data_ + " -U " + kUser + " --pwfile=" + dir_ +
             "/pw --auth-local=trust --auth-host=scram-sha-256 -E UTF8 --locale=C -N") ||
        !Run(Ctl() + " -D " + data_ + " -l " + dir_ + "/log -w -t 60 -o \"-p " +
             std::to_string(port_) + " -k " + dir_ +
             " -c listen_addresses=127.0.0.1 -c fsync=off -c full_page_writes=off\" start")) {
      // Installed but not starting is a failure, not a reason to skip.
      ADD_FAILURE() << "the test PostgreSQL server did not start (see " << dir_ << "/log and "
                    << dir_ << "/commands.log)";
      skip_reason_ = "the test PostgreSQL server did not start";
      dir_.clear();  // kept for the logs
      return;
    }
    started_ = true;
    std::string why;
    if (!Exec(Url("template1"), "CREATE EXTENSION postgis", &why)) {
      skip_reason_ = "CREATE EXTENSION postgis failed: " + why;
      return;
    }
  }

  std::string Ctl() const { return as_user_ + kBin + "/pg_ctl"; }

  bool Run(const std::string& command) const {
    const std::string log = dir_.empty() ? "/dev/null" : dir_ + "/commands.log";
    return std::system((command + " >>" + log + " 2>&1").c_str()) == 0;
  }

  static int FreePort() {
    const int s = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    socklen_t n = sizeof(a);
    int port = 0;
    if (bind(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
        getsockname(s, reinterpret_cast<sockaddr*>(&a), &n) == 0) {
      port = ntohs(a.sin_port);
    }
    close(s);
    return port;
  }

  std::string dir_, data_, as_user_, skip_reason_;
  int port_ = 0;
  bool started_ = false;
  std::atomic<int> next_database_{0};
};

}  // namespace mozard::mapdb::test
