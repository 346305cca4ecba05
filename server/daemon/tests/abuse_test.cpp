// The daemon's HTTP layer (LimitedServer, the routes, the service) under `mozard abuse`, in one
// process: the ApiServer on loopback over an empty map and a localizer without plugins, and the
// abuse command's own code as the client. No plugin, no world fixture: so that this runs in a
// sanitizer build of the daemon library alone (docs/reliability.md, "The sanitizer suite"), where
// the full daemon_integration_test needs every plugin built with the sanitizers too.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "http_api.h"
#include "mozard/core/command.h"
#include "mozard/mapdb/map_store.h"
#include "service.h"

namespace mozard::daemon {
namespace {

namespace fs = std::filesystem;

/// Runs the registered `mozard abuse` command with `args` (after the command name).
int RunAbuseCommand(const std::vector<std::string>& args) {
  for (const auto& command : cli::Registry()) {
    if (command.name != "abuse") continue;
    CLI::App app{"abuse"};
    const cli::Runner run = command.setup(app);
    std::vector<const char*> argv = {"abuse"};
    for (const auto& a : args) argv.push_back(a.c_str());
    try {
      app.parse(static_cast<int>(argv.size()), argv.data());
    } catch (const CLI::ParseError& e) {
      ADD_FAILURE() << "abuse arguments: " << e.what();
      return cli::kExitUsage;
    }
    return run();
  }
  ADD_FAILURE() << "the abuse command is not linked";
  return cli::kExitFailed;
}

TEST(DaemonLimits, InProcessDaemonStaysBoundedUnderAbuse) {
  const fs::path dir = fs::temp_directory_path() / ("mozard_abuse_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string error;
  {
    mapdb::MapStore store;
    mapdb::MapCreateOptions options;
    options.name = "abuse";
    ASSERT_TRUE(store.Create((dir / "map.mzmap").string(), options, &error)) << error;
  }
  std::ofstream(dir / "localizer.yaml") << "plugins: {}\n";
  std::ofstream(dir / "mozardd.yaml") << "daemon:\n  port: 0\n  map: map.mzmap\n"
                                         "  localizer: localizer.yaml\n  token: tok\n"
                                         "  max_json_bytes: 4096\n  max_body_bytes: 1048576\n"
                                         "  request_timeout_ms: 1500\n  idle_timeout_ms: 1500\n"
                                         "  max_connections: 40\n  max_connections_per_client: 6\n"
                                         "  max_header_bytes: 8192\n";
  DaemonConfig config;
  ASSERT_TRUE(LoadDaemonConfig((dir / "mozardd.yaml").string(), &config, &error)) << error;
  auto service = LocalizationService::Create(config, &error);
  ASSERT_TRUE(service) << error;
  {
    ApiServer api(service.get(), config.daemon.token);
    const int port = api.Bind("127.0.0.1", 0, &error);
    ASSERT_GT(port, 0) << error;
    std::thread server([&api] { api.Run(); });
    // The client is in this process too: the resident memory bounded is both together, and
    // the client's threads take the CPU the server's would have (the latency bound of 10 ms is
    // the integration test's, against the real daemon; here 50 ms, or twice the baseline).
    // MOZARD_ABUSE_REQUESTS: a longer run (e.g. 100000 in the sanitizer build).
    const char* requests = std::getenv("MOZARD_ABUSE_REQUESTS");
    const int rc = RunAbuseCommand({"--url", "http://127.0.0.1:" + std::to_string(port), "--token",
                                    "tok", "--pid", std::to_string(::getpid()), "--requests",
                                    requests ? requests : "3000", "--idle-connections", "10",
                                    "--slow-bodies", "2", "--slow-interval-ms", "250",
                                    "--max-rss-mib", "1024", "--p99-ms", "50"});
    EXPECT_EQ(rc, 0) << "mozard abuse failed (its report is above)";
    api.Stop();
    server.join();
  }
  service->Shutdown();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mozard::daemon
