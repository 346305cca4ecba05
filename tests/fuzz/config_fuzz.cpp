// Config files: the YAML reader (core/config.h) under the localizer file's reader
// (config/localizer.yaml, server::ParseLocalizerConfig) and the daemon's block
// (config/mozardd.yaml, daemon::ParseDaemonOptions). The plugins' blocks: plugin_config_fuzz.cpp.
#include "fuzz_target.h"
#include "mozard/server/localizer.h"
#include "service.h"

MOZARD_FUZZ_TARGET(config) {
  using namespace mozard;
  const std::string text = fuzz::Text(data, size);
  std::string error;
  server::LocalizerConfig localizer;
  if (!server::ParseLocalizerConfig(text, "localizer.yaml", {}, &localizer, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "localizer.yaml"));
  } else {
    std::string why;
    MOZARD_FUZZ_CHECK(localizer.collator.IsValid(&why));
    MOZARD_FUZZ_CHECK(localizer.odometry.IsValid(&why));
    MOZARD_FUZZ_CHECK(localizer.graph.IsValid(&why));
    MOZARD_FUZZ_CHECK(localizer.estimator.IsValid(&why));
  }
  daemon::DaemonOptions options;
  error.clear();
  if (!daemon::ParseDaemonOptions(text, "mozardd.yaml", &options, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "mozardd.yaml"));
  } else {
    std::string why;
    MOZARD_FUZZ_CHECK(options.IsValid(&why));
  }
  return 0;
}
