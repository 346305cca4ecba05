// The C ABI (proto-free-api/include/mozard/c_api.h): a localizer on an empty map (made once per
// process) driven by a sequence of calls decoded from the input: each call is one byte (which
// entry point) and its arguments as raw bytes (stamps, doubles that may be NaN or Inf, point
// counts that may not match the buffer: a null buffer with a count, at most the bytes left).
// Every call returns a known status and never crashes; a pose, when there is one, is finite.
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <vector>

#include "fuzz_target.h"
#include "mozard/c_api.h"
#include "mozard/mapdb/map_store.h"

namespace {

/// Reads raw values from the input; zeros once it is used up.
class Input {
 public:
  Input(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  bool empty() const { return pos_ >= size_; }
  template <typename T>
  T Get() {
    T v{};
    const std::size_t n = std::min(sizeof(T), size_ - std::min(pos_, size_));
    std::memcpy(&v, data_ + pos_, n);
    pos_ += sizeof(T);
    return v;
  }
  /// Up to `count` floats from what is left (fewer when the input ends).
  std::vector<float> Floats(std::size_t count) {
    std::vector<float> v;
    while (v.size() < count && !empty()) v.push_back(Get<float>());
    return v;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

const std::string& MapPath() {
  static const std::string path = [] {
    const auto dir = std::filesystem::temp_directory_path() /
                     ("mozard_fuzz_c_api_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const std::string file = (dir / "empty.mzmap").string();
    std::filesystem::remove(file);
    mozard::mapdb::MapStore store;
    std::string error;
    MOZARD_FUZZ_CHECK(store.Create(file, {}, &error));
    return file;
  }();
  return path;
}

bool KnownStatus(mozard_status s) { return s >= MOZARD_OK && s <= MOZARD_INTERNAL; }

}  // namespace

MOZARD_FUZZ_TARGET(c_api) {
  mozard_config config{};
  config.map = MapPath().c_str();
  mozard_localizer* l = nullptr;
  char error[256];
  MOZARD_FUZZ_CHECK(mozard_localizer_create(&config, &l, error, sizeof error) == MOZARD_OK);
  Input in(data, size);
  while (!in.empty()) {
    const std::uint8_t op = in.Get<std::uint8_t>();
    const bool null_handle = op & 0x80;  // every entry point must take a null handle
    mozard_localizer* h = null_handle ? nullptr : l;
    mozard_status s = MOZARD_OK;
    switch (op % 6) {
      case 0: {
        const auto stamp = in.Get<std::int64_t>();
        double v[3], w[3];
        for (double& x : v) x = in.Get<double>();
        for (double& x : w) x = in.Get<double>();
        s = mozard_push_odometry(h, stamp, (op & 0x40) ? nullptr : v, w);
        break;
      }
      case 1: {
        const auto stamp = in.Get<std::int64_t>();
        double a[5];
        for (double& x : a) x = in.Get<double>();
        s = mozard_push_gnss(h, stamp, a[0], a[1], a[2], a[3], a[4]);
        break;
      }
      case 2:
      case 3: {
        const bool curbs = op % 6 == 2;
        const auto stamp = in.Get<std::int64_t>();
        const std::size_t count = in.Get<std::uint8_t>();
        const std::vector<float> xyz = in.Floats(count * (curbs ? 3 : 4));
        // A buffer shorter than the count is the caller's bug the ABI cannot see: pass the count
        // the buffer holds, or a null buffer with the count.
        const std::size_t held = xyz.size() / (curbs ? 3 : 4);
        const float* p = (op & 0x40) ? nullptr : xyz.data();
        const std::size_t n = p ? held : count;
        s = curbs ? mozard_push_curbs(h, stamp, p, n) : mozard_push_lidar(h, stamp, p, n);
        break;
      }
      case 4:
        s = mozard_flush(h);
        break;
      default: {
        mozard_pose pose;
        s = mozard_get_pose(h, (op & 0x40) ? nullptr : &pose);
        if (s == MOZARD_OK && h) {
          for (double x : pose.position) MOZARD_FUZZ_CHECK(std::isfinite(x));
        }
        break;
      }
    }
    MOZARD_FUZZ_CHECK(KnownStatus(s));
    if (null_handle) MOZARD_FUZZ_CHECK(s == MOZARD_INVALID_ARGUMENT);
    MOZARD_FUZZ_CHECK(std::strlen(mozard_last_error(l)) < 4096);
  }
  mozard_localizer_free(l);
  return 0;
}
