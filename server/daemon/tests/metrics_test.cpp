#include "metrics.h"

#include <gtest/gtest.h>

namespace mozard::daemon {
namespace {

TEST(Metrics, HistogramIsCumulative) {
  Histogram h({1, 10});
  h.Observe(0.5);
  h.Observe(5);
  h.Observe(50);
  std::string out;
  h.Write("x_ms", "plugin=\"a\"", &out);
  EXPECT_NE(out.find("x_ms_bucket{plugin=\"a\",le=\"1\"} 1\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_ms_bucket{plugin=\"a\",le=\"10\"} 2\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_ms_bucket{plugin=\"a\",le=\"+Inf\"} 3\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_ms_count{plugin=\"a\"} 3\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_ms_sum{plugin=\"a\"} 55.5\n"), std::string::npos) << out;
}

TEST(Metrics, PerPluginCounts) {
  Metrics m;
  server::FrameReport r;
  server::PluginFrameReport p;
  p.plugin = "curbstones";
  p.accepted = true;
  p.milliseconds = 2.0;
  r.plugins = {p};
  m.RecordFrame(r);
  r.plugins[0].accepted = false;
  m.RecordFrame(r);
  m.RecordFrame(r);
  m.RecordIngest("odometry", 202);
  const std::string text = m.Render({});
  EXPECT_NE(text.find("mozard_plugin_accepted_total{plugin=\"curbstones\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("mozard_plugin_rejected_total{plugin=\"curbstones\"} 2\n"), std::string::npos);
  EXPECT_NE(text.find("mozard_plugin_latency_ms_count{plugin=\"curbstones\"} 3\n"), std::string::npos);
  EXPECT_NE(text.find("mozard_frames_total 3\n"), std::string::npos);
  EXPECT_NE(text.find("mozard_ingest_requests_total{stream=\"odometry\",code=\"202\"} 1\n"),
            std::string::npos);
  EXPECT_NE(text.find("# TYPE mozard_graph_solve_ms histogram"), std::string::npos);
}

TEST(Metrics, StaleTilesOnlyWithTheDetectorRunning) {
  Metrics m;
  EXPECT_EQ(m.Render({}).find("mozard_stale_tiles"), std::string::npos);  // no occupancy layer
  Metrics::Sampled s;
  s.has_stale_tiles = true, s.stale_tiles = 2, s.observed_tiles = 9;
  const std::string text = m.Render(s);
  EXPECT_NE(text.find("# TYPE mozard_stale_tiles gauge\n"), std::string::npos) << text;
  EXPECT_NE(text.find("\nmozard_stale_tiles 2\n"), std::string::npos) << text;
  EXPECT_NE(text.find("\nmozard_stale_tiles_observed 9\n"), std::string::npos) << text;
}

}  // namespace
}  // namespace mozard::daemon
