#include "mozard/rig.h"

#include <cmath>

namespace mozard {

std::string ToString(CameraModel::Type type) {
  return type == CameraModel::Type::kEquidistant ? "equidistant" : "pinhole-radtan";
}

bool ParseCameraType(const std::string& text, CameraModel::Type* type) {
  if (text == "pinhole-radtan") {
    *type = CameraModel::Type::kPinholeRadTan;
    return true;
  }
  if (text == "equidistant") {
    *type = CameraModel::Type::kEquidistant;
    return true;
  }
  return false;
}

bool CameraModel::IsValid(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = "camera '" + name + "': " + what;
    return false;
  };
  if (name.empty()) return fail("name must not be empty");
  if (width <= 0 || height <= 0) return fail("width and height must be positive");
  if (!(fx > 0) || !(fy > 0) || !std::isfinite(fx) || !std::isfinite(fy))
    return fail("fx and fy must be positive and finite");
  if (!std::isfinite(cx) || !std::isfinite(cy)) return fail("cx and cy must be finite");
  for (double d : distortion)
    if (!std::isfinite(d)) return fail("distortion coefficients must be finite");
  if (type == Type::kPinholeRadTan && distortion.size() != 4 && distortion.size() != 5)
    return fail("pinhole-radtan takes 4 or 5 distortion coefficients (k1 k2 p1 p2 [k3]), got " +
                std::to_string(distortion.size()));
  if (type == Type::kEquidistant && distortion.size() != 4)
    return fail("equidistant takes 4 distortion coefficients (k1 k2 k3 k4), got " +
                std::to_string(distortion.size()));
  if (!T_BC.translation().allFinite()) return fail("T_BC must be finite");
  return true;
}

const CameraModel* SensorRig::FindCamera(const std::string& name) const {
  for (const auto& c : cameras)
    if (c.name == name) return &c;
  return nullptr;
}

bool SensorRig::IsValid(std::string* error) const {
  for (size_t i = 0; i < cameras.size(); ++i) {
    if (!cameras[i].IsValid(error)) return false;
    for (size_t j = 0; j < i; ++j)
      if (cameras[j].name == cameras[i].name) {
        if (error) *error = "camera name '" + cameras[i].name + "' appears twice";
        return false;
      }
  }
  return true;
}

}  // namespace mozard
