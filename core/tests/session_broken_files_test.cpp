// Every reader of the session format gets broken files: it must fail with the file name and a line
// or byte offset, never crash or read out of bounds (run under ASan: make asan-test).
#include <cstring>

#include <gtest/gtest.h>

#include "mozard/core/session.h"
#include "test_dir.h"

namespace mozard::session {
namespace {

using mozard::testing::TempDir;

struct Case {
  const char* name;
  std::string content;
  const char* expect;  // substring of the error
};

std::string Bytes(const void* p, size_t n) { return std::string(static_cast<const char*>(p), n); }

TEST(BrokenFiles, Tum) {
  TempDir tmp;
  const std::vector<Case> cases = {
      {"fields.tum", "1.0 0 0 0 0 0 0\n", ":1: expected 8 fields"},
      {"nan.tum", "1.0 nan 0 0 0 0 0 1\n", ":1: field 2 is not a finite number"},
      {"word.tum", "# c\n1.0 0 0 0 0 0 0 1\n2.0 0 x 0 0 0 0 1\n", ":3: field 3"},
      {"quat.tum", "1.0 0 0 0 0 0 0 2\n", "not of unit length"},
      {"order.tum", "2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n", ":2: stamps must increase"},
  };
  for (const auto& c : cases) {
    tmp.Write(c.name, c.content);
    std::vector<StampedPose> poses;
    std::string err;
    EXPECT_FALSE(ReadTum(tmp / c.name, &poses, &err)) << c.name;
    EXPECT_NE(err.find(c.name), std::string::npos) << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
  std::vector<StampedPose> poses;
  std::string err;
  EXPECT_FALSE(ReadTum(tmp / "absent.tum", &poses, &err));
  EXPECT_NE(err.find("cannot open"), std::string::npos);
}

TEST(BrokenFiles, OdometryAndGnssCsv) {
  TempDir tmp;
  const std::string oh = "stamp_ns,vx,vy,vz,wx,wy,wz\n";
  const std::string gh = "stamp_ns,lat_deg,lon_deg,alt_m,sigma_h_m,sigma_v_m\n";
  const std::vector<Case> odo = {
      {"o_empty.csv", "", "empty file"},
      {"o_header.csv", "t,vx\n", ":1: expected the header"},
      {"o_fields.csv", oh + "1,2,3\n", ":2: expected 7 fields, got 3"},
      {"o_stamp.csv", oh + "1.5,0,0,0,0,0,0\n", ":2: field 1 (stamp_ns) is not an integer"},
      {"o_inf.csv", oh + "1,inf,0,0,0,0,0\n", ":2: field 2 is not a finite number"},
      {"o_dup.csv", oh + "5,0,0,0,0,0,0\n5,0,0,0,0,0,0\n", ":3: stamps must increase"},
      {"o_trunc.csv", oh + "5,0,0,0,0,0,0\n6,0,0,", ":3: expected 7 fields"},
      {"o_huge.csv", oh + "99999999999999999999,0,0,0,0,0,0\n", "not an integer"},
  };
  for (const auto& c : odo) {
    tmp.Write(c.name, c.content);
    std::vector<WheelOdometry> v;
    std::string err;
    EXPECT_FALSE(ReadOdometryCsv(tmp / c.name, &v, &err)) << c.name;
    EXPECT_NE(err.find(c.name), std::string::npos) << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
  const std::vector<Case> gnss = {
      {"g_lat.csv", gh + "1,91,8,0,1,1\n", ":2: latitude must be in"},
      {"g_sigma.csv", gh + "1,49,8,0,0,1\n", ":2: sigmas must be positive"},
      {"g_text.csv", gh + "1,49,eight,0,1,1\n", ":2: field 3"},
  };
  for (const auto& c : gnss) {
    tmp.Write(c.name, c.content);
    std::vector<GnssFix> v;
    std::string err;
    EXPECT_FALSE(ReadGnssCsv(tmp / c.name, &v, &err)) << c.name;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
}

TEST(BrokenFiles, Pcd) {
  TempDir tmp;
  const std::string head =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\n";
  float three[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  float nan_pt[9] = {1, 2, 3, NAN, 5, 6, 7, 8, 9};
  const std::vector<Case> cases = {
      {"nodata.pcd", "VERSION 0.7\nFIELDS x y z\n", "no DATA line"},
      {"noeol.pcd", "VERSION 0.7\nFIELDS x y z", "header ends without DATA"},
      {"trunc.pcd", head + "DATA binary\n" + Bytes(three, 20), "truncated binary data"},
      {"nan.pcd", head + "DATA binary\n" + Bytes(nan_pt, 36), "point 1 is not finite"},
      {"noz.pcd", "FIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n", "must include x y z"},
      {"double.pcd", "FIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n", "must be float32"},
      {"ascii_short.pcd", head + "DATA ascii\n1 2 3\n4 5 6\n", "truncated: 3 points announced, 2 found"},
      {"ascii_bad.pcd", head + "DATA ascii\n1 2 3\n4 x 6\n7 8 9\n", ":11: x y z must be finite"},
      {"compressed.pcd", head + "DATA binary_compressed\n", "not supported"},
      {"mismatch.pcd", "FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n", "same length"},
      {"points.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 3\nDATA ascii\n", "differs from POINTS"},
      {"huge.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4000000000000\nHEIGHT 1\nPOINTS 4000000000000\nDATA binary\n", "truncated"},
      {"key.pcd", "FOO 1\n", ":1: unknown PCD header key 'FOO'"},
      // Found by fuzzing (tests/fuzz/corpus/pcd/crash-whitespace-header-line): a line of a vertical
      // tab survived Trim and had no fields; the reader read the first of none.
      {"vtab.pcd", " \v\n", ":1: a header line of white space only"},
      // Found by fuzzing (corpus/pcd/crash-no-points-no-width): the count was -1, reserve threw.
      {"nocount.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nDATA ascii\n1 2 3\n", "no POINTS and no WIDTH"},
      {"area.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 9223372036854775807\nHEIGHT 2\nDATA ascii\n",
       "WIDTH * HEIGHT is too large"},
      // Found by fuzzing (corpus/pcd/crash-beyond-float32): a finite double, float32 infinity.
      {"float_range.pcd", head + "DATA ascii\n1 2 3\n4 5 6\n7 8 " + std::string(80, '6') + "\n",
       ":12: x y z must fit in float32"},
  };
  for (const auto& c : cases) {
    tmp.Write(c.name, c.content);
    std::vector<Eigen::Vector3f> pts;
    std::string err;
    EXPECT_FALSE(ReadPcd(tmp / c.name, &pts, &err)) << c.name;
    EXPECT_NE(err.find(c.name), std::string::npos) << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
}

TEST(BrokenFiles, KittiBinAndKeypoints) {
  TempDir tmp;
  float pts[8] = {1, 2, 3, 0, 4, 5, INFINITY, 0};
  tmp.Write("odd.bin", Bytes(pts, 20));
  tmp.Write("inf.bin", Bytes(pts, 32));
  std::vector<LidarPoint> lp;
  std::string err;
  EXPECT_FALSE(ReadKittiBin(tmp / "odd.bin", &lp, &err));
  EXPECT_NE(err.find("odd.bin: byte 16: truncated"), std::string::npos) << err;
  EXPECT_FALSE(ReadKittiBin(tmp / "inf.bin", &lp, &err));
  EXPECT_NE(err.find("byte 16: point 1 is not finite"), std::string::npos) << err;
  tmp.Write("empty.bin", "");
  EXPECT_FALSE(ReadKittiBin(tmp / "empty.bin", &lp, &err));
  EXPECT_NE(err.find("empty.bin: no points (an empty scan file)"), std::string::npos) << err;
  EXPECT_FALSE(WriteKittiBin(tmp / "none.bin", {}, &err));
  EXPECT_NE(err.find("none.bin: refusing to write a scan without points"), std::string::npos) << err;

  auto header = [](const char* magic, std::uint32_t version, std::uint32_t count, std::uint32_t desc) {
    std::string h(magic, 4);
    h += Bytes(&version, 4) + Bytes(&count, 4) + Bytes(&desc, 4);
    return h;
  };
  const std::string record(24, '\0');
  const std::vector<Case> cases = {
      {"short.kpt", "MZK", "truncated header"},
      {"magic.kpt", header("PNG\x89", 1, 0, 32), "magic 'MZKP' missing"},
      {"version.kpt", header("MZKP", 7, 0, 32), "unsupported version 7"},
      {"desc.kpt", header("MZKP", 1, 0, 0), "descriptor size 0"},
      {"count.kpt", header("MZKP", 1, 1000000000, 32) + record, "does not match 1000000000 keypoints"},
      {"trunc.kpt", header("MZKP", 1, 2, 32) + record + record + std::string(40, 'a'), "does not match 2 keypoints"},
  };
  for (const auto& c : cases) {
    tmp.Write(c.name, c.content);
    CameraFrame f;
    EXPECT_FALSE(ReadKeypoints(tmp / c.name, &f, &err)) << c.name;
    EXPECT_NE(err.find(c.name), std::string::npos) << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
  float nan_rec[6] = {1, NAN, 3, 4, 5, 0};
  tmp.Write("nan.kpt", header("MZKP", 1, 1, 1) + Bytes(nan_rec, 24) + "x");
  CameraFrame f;
  EXPECT_FALSE(ReadKeypoints(tmp / "nan.kpt", &f, &err));
  EXPECT_NE(err.find("keypoint 0 has a value that is not finite"), std::string::npos) << err;
}

// Found by fuzzing (tests/fuzz/corpus/session_yaml/crash-key-not-a-string): a key that is a list
// threw yaml-cpp's bad conversion out of the reader.
TEST(BrokenFiles, SessionYamlKeysThatAreNotStrings) {
  SessionInfo info;
  std::string err;
  EXPECT_FALSE(ParseSessionInfo("format_version: 1\nname: s\n[a, b]: 3\n", "s.yaml", &info, &err));
  EXPECT_NE(err.find("s.yaml:3:1: a key of session.yaml is not a string"), std::string::npos) << err;
  EXPECT_FALSE(ParseSessionInfo(
      "format_version: 1\nname: s\nrig:\n  cameras:\n    - {name: f, {x: 1}: 2}\n", "s.yaml", &info, &err));
  EXPECT_NE(err.find("s.yaml:5:"), std::string::npos) << err;
}

TEST(BrokenFiles, SessionYamlAndDirectory) {
  TempDir tmp;
  const std::string cam =
      "rig:\n  cameras:\n    - name: front\n      model: equidistant\n      width: 640\n      height: 400\n"
      "      intrinsics: [300, 300, 320, 200]\n      distortion: [0, 0, 0, 0]\n"
      "      T_BC: {translation: [0, 0, 1], rotation_xyzw: [0, 0, 0, 1]}\n";
  const std::vector<Case> cases = {
      {"syntax.yaml", "name: [a\n", "YAML syntax error"},
      {"version.yaml", "format_version: 9\nname: a\n", ":1:17: format_version 9 is not supported"},
      {"noname.yaml", "format_version: 1\n", "missing key 'name'"},
      {"unknown.yaml", "format_version: 1\nname: a\ncolour: red\n", ":3:1: unknown key 'colour'"},
      {"model.yaml", "format_version: 1\nname: a\n" + std::string(cam).replace(cam.find("equidistant"), 11, "fisheye"),
       ":6:14: model must be 'pinhole-radtan' or 'equidistant'"},
      {"intr.yaml", "format_version: 1\nname: a\n" + std::string(cam).replace(cam.find("[300, 300, 320, 200]"), 20, "[300, 320, 200]"),
       "'intrinsics' must have 4 numbers, got 3"},
      {"quat.yaml", "format_version: 1\nname: a\n" + std::string(cam).replace(cam.find("[0, 0, 0, 1]"), 12, "[0, 0, 0, 3]"),
       "unit quaternion"},
      {"focal.yaml", "format_version: 1\nname: a\n" + std::string(cam).replace(cam.find("[300, 300"), 9, "[-3, 300"),
       "fx and fy must be positive"},
      {"geo.yaml", "format_version: 1\nname: a\ngeo_reference: {latitude_deg: 123, longitude_deg: 0, altitude_m: 0}\n",
       "out of range"},
  };
  for (const auto& c : cases) {
    tmp.Write(c.name, c.content);
    SessionInfo info;
    std::string err;
    EXPECT_FALSE(ReadSessionInfo(tmp / c.name, &info, &err)) << c.name;
    EXPECT_NE(err.find(c.name), std::string::npos) << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
  // A directory whose files are fine except one badly named curb file.
  std::filesystem::create_directories(tmp / "s/curbs");
  tmp.Write("s/session.yaml", "format_version: 1\nname: a\n" + cam);
  tmp.Write("s/curbs/12abc.pcd", "");
  SessionReader r;
  std::string err;
  EXPECT_FALSE(r.Open(tmp / "s", &err));
  EXPECT_NE(err.find("12abc.pcd: unexpected file name"), std::string::npos) << err;
  std::filesystem::remove(tmp / "s/curbs/12abc.pcd");
  std::filesystem::create_directories(tmp / "s/keypoints/rear");
  EXPECT_FALSE(r.Open(tmp / "s", &err));
  EXPECT_NE(err.find("'rear' is not a camera of the rig"), std::string::npos) << err;
  std::filesystem::remove(tmp / "s/keypoints/rear");
  tmp.Write("s/odometry.csv", "bad\n");
  EXPECT_FALSE(r.Open(tmp / "s", &err));
  EXPECT_NE(err.find("odometry.csv:1: expected the header"), std::string::npos) << err;
}

}  // namespace
}  // namespace mozard::session
