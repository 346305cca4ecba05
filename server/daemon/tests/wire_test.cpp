#include "service.h"
#include "wire.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace mozard::daemon {
namespace {

nlohmann::json Parse(const std::string& text) {
  nlohmann::json j;
  std::string error;
  EXPECT_TRUE(ParseObject(text, &j, &error)) << error;
  return j;
}

TEST(Wire, OdometryRoundTrip) {
  WheelOdometry m;
  m.stamp = Stamp(123456789);
  m.linear_velocity_B = {1.5, 0.0, 0.0};
  m.angular_velocity_B = {0.0, 0.0, 0.1};
  WheelOdometry back;
  std::string error;
  ASSERT_TRUE(DecodeOdometry(Parse(EncodeOdometry(m).dump()), &back, &error)) << error;
  EXPECT_EQ(back.stamp, m.stamp);
  EXPECT_EQ(back.linear_velocity_B, m.linear_velocity_B);
  EXPECT_EQ(back.angular_velocity_B, m.angular_velocity_B);
}

TEST(Wire, RejectsBadJson) {
  nlohmann::json j;
  std::string error;
  EXPECT_FALSE(ParseObject("{\"stamp_ns\": ", &j, &error));
  EXPECT_NE(error.find("malformed JSON"), std::string::npos);
  EXPECT_FALSE(ParseObject("[1, 2]", &j, &error));
  EXPECT_NE(error.find("JSON object"), std::string::npos);
  EXPECT_FALSE(ParseObject("{\"a\": NaN}", &j, &error));
}

TEST(Wire, OdometryFieldErrorsNameTheField) {
  WheelOdometry m;
  std::string error;
  const std::string ok_rest = R"("angular_velocity_B": [0, 0, 0])";
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": 1.5, "linear_velocity_B": [1, 0, 0], )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("stamp_ns: must be an integer"), std::string::npos) << error;
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": -4, "linear_velocity_B": [1, 0, 0], )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("stamp_ns"), std::string::npos) << error;
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": 4, "linear_velocity_B": [1, 0], )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("linear_velocity_B: must be an array of 3"), std::string::npos) << error;
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": 4, "linear_velocity_B": [1, "x", 0], )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("linear_velocity_B[1]: must be a number"), std::string::npos) << error;
  nlohmann::json j;
  EXPECT_FALSE(ParseObject(R"({"stamp_ns": 4, "linear_velocity_B": [1e999, 0, 0]})", &j, &error));
  EXPECT_NE(error.find("malformed JSON"), std::string::npos) << error;
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": 4, "linear_velocity_B": [1, 0, 0], "speed": 3, )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("speed: unknown field"), std::string::npos) << error;
  EXPECT_FALSE(DecodeOdometry(Parse(R"({"stamp_ns": 4, )" + ok_rest + "}"), &m, &error));
  EXPECT_NE(error.find("linear_velocity_B: required"), std::string::npos) << error;
}

TEST(Wire, GnssRanges) {
  GnssFix m;
  std::string error;
  EXPECT_TRUE(DecodeGnss(Parse(R"({"stamp_ns": 1, "latitude_deg": 47.3, "longitude_deg": 8.5, "altitude_m": 400})"), &m, &error)) << error;
  EXPECT_DOUBLE_EQ(m.horizontal_sigma_m, GnssFix{}.horizontal_sigma_m);
  EXPECT_FALSE(DecodeGnss(Parse(R"({"stamp_ns": 1, "latitude_deg": 97.3, "longitude_deg": 8.5, "altitude_m": 400})"), &m, &error));
  EXPECT_NE(error.find("latitude_deg"), std::string::npos);
  EXPECT_FALSE(DecodeGnss(Parse(R"({"stamp_ns": 1, "latitude_deg": 7.3, "longitude_deg": 8.5, "altitude_m": 400, "horizontal_sigma_m": 0})"), &m, &error));
  EXPECT_NE(error.find("horizontal_sigma_m"), std::string::npos);
}

TEST(Wire, CurbsBinaryRoundTripAndErrors) {
  CurbObservation m;
  m.points_B = {{1, 2, 3}, {-4, 5.5f, 0}};
  CurbObservation back;
  std::string error;
  ASSERT_TRUE(DecodeCurbsBinary(EncodeCurbsBinary(m), &back, &error)) << error;
  ASSERT_EQ(back.points_B.size(), 2u);
  EXPECT_EQ(back.points_B[1], m.points_B[1]);
  EXPECT_FALSE(DecodeCurbsBinary(std::string(13, '\0'), &back, &error));
  EXPECT_NE(error.find("multiple of 12"), std::string::npos);
  m.points_B[1].x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(DecodeCurbsBinary(EncodeCurbsBinary(m), &back, &error));
  EXPECT_NE(error.find("point 1 is not finite"), std::string::npos) << error;
}

TEST(Wire, KeypointsRoundTripAndTruncation) {
  CameraFrame f;
  f.keypoints.resize(3);
  f.keypoints[2].x = 17.5f;
  f.keypoints[2].octave = 2;
  f.descriptor_bytes = 32;
  f.descriptors.assign(3 * 32, 7);
  const std::string body = EncodeKeypoints(f);
  CameraFrame back;
  std::string error;
  ASSERT_TRUE(DecodeKeypoints(body, &back, &error)) << error;
  EXPECT_EQ(back.keypoints.size(), 3u);
  EXPECT_EQ(back.keypoints[2].x, 17.5f);
  EXPECT_EQ(back.keypoints[2].octave, 2);
  EXPECT_EQ(back.descriptors, f.descriptors);
  EXPECT_FALSE(DecodeKeypoints(body.substr(0, body.size() - 1), &back, &error));
  EXPECT_NE(error.find("announces"), std::string::npos);
  EXPECT_FALSE(DecodeKeypoints("XXXX" + body.substr(4), &back, &error));
  // tests/fuzz/corpus/daemon_binary/crash-zero-descriptor-bytes: no keypoints of 0 bytes each.
  const std::string zero("MZKP\x01\0\0\0\0\0\0\0\0\0\0\0", 16);
  EXPECT_FALSE(DecodeKeypoints(zero, &back, &error));
  EXPECT_NE(error.find("byte 12: descriptor_bytes 0 not in 1..4096"), std::string::npos) << error;
}

TEST(Wire, StampText) {
  Stamp s;
  std::string error;
  EXPECT_TRUE(ParseStampText("1000000001", "stamp_ns", &s, &error));
  EXPECT_EQ(s.ns, 1000000001);
  EXPECT_FALSE(ParseStampText("-1", "stamp_ns", &s, &error));
  EXPECT_FALSE(ParseStampText("1e9", "stamp_ns", &s, &error));
  EXPECT_FALSE(ParseStampText("99999999999999999999", "stamp_ns", &s, &error));
}

TEST(Wire, InitializeRequests) {
  InitializeRequest r;
  std::string error;
  EXPECT_TRUE(DecodeInitialize(Parse(R"({"stamp_ns": 5, "pose": {"position": [1, 2, 3], "orientation": [0, 0, 0, 1]}})"), &r, &error)) << error;
  EXPECT_TRUE(r.from_pose);
  EXPECT_EQ(r.T_MB.pose.translation().y(), 2.0);
  EXPECT_FALSE(DecodeInitialize(Parse(R"({"stamp_ns": 5, "pose": {"position": [1, 2, 3], "orientation": [0, 0, 0, 2]}})"), &r, &error));
  EXPECT_NE(error.find("unit quaternion"), std::string::npos);
  EXPECT_FALSE(DecodeInitialize(Parse(R"({"stamp_ns": 5})"), &r, &error));
  EXPECT_TRUE(DecodeInitialize(Parse(R"({"gnss": {"stamp_ns": 5, "latitude_deg": 1, "longitude_deg": 2, "altitude_m": 3}})"), &r, &error)) << error;
  EXPECT_FALSE(r.from_pose);
  EXPECT_EQ(r.stamp.ns, 5);
}

}  // namespace
}  // namespace mozard::daemon

// The HTTP layer's limits (docs/api.md, "Limits of the HTTP layer"): documented defaults, each key
// read, out-of-range values refused with the key's name.
TEST(DaemonOptionsLimits, DefaultsAreReadAndOutOfRangeValuesNamed) {
  mozard::daemon::DaemonOptions o;
  std::string error;
  ASSERT_TRUE(mozard::daemon::ParseDaemonOptions("daemon:\n  localizer: l.yaml\n", "d.yaml", &o, &error))
      << error;
  EXPECT_EQ(o.max_connections, 64);
  EXPECT_EQ(o.max_connections_per_client, 12);
  EXPECT_EQ(o.max_header_bytes, 16384);
  EXPECT_EQ(o.request_timeout_ms, 10000);
  EXPECT_EQ(o.idle_timeout_ms, 10000);
  ASSERT_TRUE(mozard::daemon::ParseDaemonOptions(
      "daemon:\n  localizer: l.yaml\n  max_connections: 20\n  max_connections_per_client: 3\n"
      "  max_header_bytes: 4096\n  request_timeout_ms: 500\n  idle_timeout_ms: 700\n",
      "d.yaml", &o, &error))
      << error;
  EXPECT_EQ(o.max_connections, 20);
  EXPECT_EQ(o.max_connections_per_client, 3);
  EXPECT_EQ(o.max_header_bytes, 4096);
  EXPECT_EQ(o.request_timeout_ms, 500);
  EXPECT_EQ(o.idle_timeout_ms, 700);
  const std::pair<const char*, const char*> bad[] = {
      {"max_connections: 2", "max_connections"},               // fewer than http_threads
      {"max_connections_per_client: 0", "max_connections_per_client"},
      {"max_connections_per_client: 65", "max_connections_per_client"},
      {"max_header_bytes: 100", "max_header_bytes"},
      {"request_timeout_ms: 10", "request_timeout_ms"},
      {"idle_timeout_ms: -1", "idle_timeout_ms"},
  };
  for (const auto& [line, key] : bad) {
    mozard::daemon::DaemonOptions r;
    error.clear();
    EXPECT_FALSE(mozard::daemon::ParseDaemonOptions(
        std::string("daemon:\n  localizer: l.yaml\n  ") + line + "\n", "d.yaml", &r, &error))
        << line;
    EXPECT_NE(error.find(key), std::string::npos) << line << ": " << error;
    EXPECT_NE(error.find("d.yaml"), std::string::npos) << error;
  }
}
