/// mozardd: the long-running localization daemon (docs/api.md).
///
///   mozardd --config config/mozardd.yaml [--map FILE] [--bind ADDR] [--port N]
///
/// SIGTERM / SIGINT: stop accepting requests, finish the queued measurements, flush, exit 0.
/// SIGHUP: re-read the localizer file and reconfigure the plugins.

#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "http_api.h"
#include "mozard/core/command.h"
#include "mozard/mapdb/map_store.h"
#include "service.h"

namespace {

using namespace mozard;

int Run(const std::string& config_path, const std::string& map, const std::string& bind, int port,
        const std::string& log_level) {
  // Logs go to stderr (journald); stdout carries only the start and stop lines.
  spdlog::set_default_logger(spdlog::stderr_color_mt("mozardd"));
  spdlog::set_level(spdlog::level::from_str(log_level));
  // Block the signals in every thread; one thread takes them with sigwait.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  daemon::DaemonConfig config;
  std::string error;
  if (!daemon::LoadDaemonConfig(config_path, &config, &error)) {
    std::fprintf(stderr, "mozardd: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  if (!map.empty()) {
    config.daemon.map =
        mapdb::IsDatabaseUrl(map) ? map : std::filesystem::absolute(map).string();
  }
  if (!bind.empty()) config.daemon.bind = bind;
  if (port >= 0) config.daemon.port = port;
  if (const char* env = std::getenv("MOZARD_TOKEN"); env && *env) config.daemon.token = env;
  if (config.daemon.token.empty()) {
    spdlog::warn("no token configured (daemon.token or MOZARD_TOKEN): write endpoints answer 403");
  }

  auto service = daemon::LocalizationService::Create(config, &error);
  if (!service) {
    std::fprintf(stderr, "mozardd: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  daemon::ApiServer api(service.get(), config.daemon.token);
  const int bound = api.Bind(config.daemon.bind, config.daemon.port, &error);
  if (bound < 0) {
    std::fprintf(stderr, "mozardd: %s\n", error.c_str());
    service->Shutdown();
    return cli::kExitFailed;
  }
  // The first line on stdout (tests and scripts read the port from it).
  std::printf("mozardd: listening on http://%s:%d (map %s, plugins:", config.daemon.bind.c_str(),
              bound, mapdb::PrintableLocation(config.daemon.map).c_str());
  for (const auto& name : service->plugin_names()) std::printf(" %s", name.c_str());
  std::printf(")\n");
  std::fflush(stdout);

  std::thread signal_thread([&] {
    for (;;) {
      int sig = 0;
      if (sigwait(&signals, &sig) != 0) continue;
      if (sig == SIGHUP) {
        const daemon::Outcome out = service->Reload();
        if (out.ok()) spdlog::info("SIGHUP: {}", out.message);
        else spdlog::error("SIGHUP: reload refused, old options kept: {}", out.message);
        continue;
      }
      spdlog::info("{}: shutting down", sig == SIGTERM ? "SIGTERM" : "SIGINT");
      api.Stop();
      return;
    }
  });
  api.Run();  // returns after Stop() and the in-flight requests
  signal_thread.join();
  service->Shutdown();  // finishes the queue and flushes the Localizer
  const auto summary = service->summary();
  spdlog::info("stopped: {}", summary.BriefReport());
  std::printf("mozardd: stopped after %lld frames\n", static_cast<long long>(summary.frames));
  return cli::kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mozardd: the MOZARD localization daemon (HTTP API: docs/api.md)"};
  std::string config_path, map, bind, log_level = "info";
  int port = -1;
  app.add_option("--config", config_path, "Daemon config (config/mozardd.yaml)")->required();
  app.add_option("--map", map, "Map file or postgresql:// URL (overrides daemon.map)");
  app.add_option("--bind", bind, "Listen address (overrides daemon.bind; default 127.0.0.1)");
  app.add_option("--port", port, "Port (overrides daemon.port; 0 = any free port)")
      ->check(CLI::Range(0, 65535));
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  CLI11_PARSE(app, argc, argv);
  return Run(config_path, map, bind, port, log_level);
}
