#include "mozard/core/config.h"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>

namespace mozard::config {

struct Section::State {
  std::string file;
  YAML::Node root;
  std::set<std::string> used;      // dotted paths that were read (values, skipped blocks, sections)
  std::set<std::string> sections;  // dotted paths read as nested sections (checked key by key)
  std::vector<std::string> errors;
};

struct Section::Impl {
  std::shared_ptr<State> state;
  YAML::Node node;  // the mapping of this section (may be undefined when absent)
  std::string path;
};

namespace {

std::string Join(const std::string& path, const std::string& key) {
  return path.empty() ? key : path + "." + key;
}

std::string MarkText(const std::string& file, const YAML::Mark& m) {
  if (m.is_null()) return file;
  return file + ":" + std::to_string(m.line + 1) + ":" + std::to_string(m.column + 1);
}

std::string Scalar(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + n.Scalar() + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "nothing";
}

}  // namespace

Section::Section() : impl_(std::make_unique<Impl>()) {
  impl_->state = std::make_shared<State>();
}
Section::~Section() = default;
Section::Section(const Section& o) : impl_(std::make_unique<Impl>(*o.impl_)) {}
Section& Section::operator=(const Section& o) {
  *impl_ = *o.impl_;
  return *this;
}

bool Section::LoadString(const std::string& yaml, const std::string& source_name, Section* root,
                         std::string* error) {
  auto state = std::make_shared<State>();
  state->file = source_name;
  try {
    state->root = YAML::Load(yaml);
  } catch (const YAML::Exception& e) {
    if (error) *error = MarkText(source_name, e.mark) + ": YAML syntax error: " + e.msg;
    return false;
  }
  if (state->root.IsNull() || !state->root.IsDefined()) {
    state->root = YAML::Node(YAML::NodeType::Map);
  }
  if (!state->root.IsMap()) {
    if (error) *error = source_name + ": the top level must be a mapping of keys to values";
    return false;
  }
  root->impl_->state = state;
  root->impl_->node = state->root;
  root->impl_->path.clear();
  return true;
}

bool Section::LoadFile(const std::string& path, Section* root, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    if (error) *error = path + ": cannot open the configuration file";
    return false;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  return LoadString(ss.str(), path, root, error);
}

bool Section::Has(const std::string& key) const {
  return impl_->node.IsMap() && impl_->node[key].IsDefined();
}

std::vector<std::string> Section::Keys() const {
  std::vector<std::string> keys;
  if (!impl_->node.IsMap()) return keys;
  for (const auto& kv : impl_->node) {
    // Found by fuzzing (tests/fuzz/corpus/config/crash-complex-key): a key that is a mapping
    // ("? a: b") threw from as<std::string>. It is an error (reported by Finish), not a name.
    if (!kv.first.IsScalar()) {
      impl_->state->errors.push_back(MarkText(impl_->state->file, kv.first.Mark()) + ": a key of '" +
                                     (impl_->path.empty() ? std::string("the top level") : impl_->path) +
                                     "' is not a string");
      continue;
    }
    keys.push_back(kv.first.Scalar());
  }
  return keys;
}

Section Section::Child(const std::string& key) {
  Section child;
  child.impl_->state = impl_->state;
  child.impl_->path = Join(impl_->path, key);
  impl_->state->used.insert(child.impl_->path);
  impl_->state->sections.insert(child.impl_->path);
  if (Has(key)) {
    YAML::Node n = impl_->node[key];
    if (n.IsMap()) {
      child.impl_->node = n;
    } else if (!n.IsNull()) {
      impl_->state->errors.push_back(MarkText(impl_->state->file, n.Mark()) + ": key '" +
                                     child.impl_->path + "' must be a mapping, got " + Scalar(n));
    }
  }
  return child;
}

namespace {
template <typename T>
bool Convert(const YAML::Node& n, T* out) {
  if (!n.IsScalar()) return false;
  try {
    *out = n.as<T>();
    return true;
  } catch (const YAML::Exception&) {
    return false;
  }
}
}  // namespace

#define MOZARD_CONFIG_GET(TYPE, WHAT, EXTRA_CHECK)                                           \
  void Section::Get(const std::string& key, TYPE* value) {                                   \
    const std::string full = Join(impl_->path, key);                                         \
    impl_->state->used.insert(full);                                                         \
    if (!Has(key)) return;                                                                   \
    const YAML::Node n = impl_->node[key];                                                   \
    TYPE v{};                                                                                \
    if (!Convert(n, &v) || !(EXTRA_CHECK)) {                                                 \
      impl_->state->errors.push_back(MarkText(impl_->state->file, n.Mark()) + ": key '" +    \
                                     full + "' must be " WHAT ", got " + Scalar(n));         \
      return;                                                                                \
    }                                                                                        \
    *value = v;                                                                              \
  }

MOZARD_CONFIG_GET(double, "a finite number", std::isfinite(v))
MOZARD_CONFIG_GET(float, "a finite number", std::isfinite(v))
MOZARD_CONFIG_GET(int, "an integer", true)
MOZARD_CONFIG_GET(std::int64_t, "an integer", true)
MOZARD_CONFIG_GET(bool, "true or false", true)
MOZARD_CONFIG_GET(std::string, "a string", true)
#undef MOZARD_CONFIG_GET

namespace {
template <typename T>
bool ConvertList(const YAML::Node& n, std::vector<T>* out) {
  if (!n.IsSequence()) return false;
  out->clear();
  for (const auto& e : n) {
    T v{};
    if (!Convert(e, &v)) return false;
    if constexpr (std::is_floating_point_v<T>) {
      if (!std::isfinite(v)) return false;
    }
    out->push_back(v);
  }
  return true;
}
}  // namespace

void Section::GetDegrees(const std::string& key, double* radians) {
  double degrees = *radians * 180.0 / M_PI;
  Get(key, &degrees);
  *radians = degrees * M_PI / 180.0;
}

void Section::Get(const std::string& key, std::vector<double>* value) {
  const std::string full = Join(impl_->path, key);
  impl_->state->used.insert(full);
  if (!Has(key)) return;
  const YAML::Node n = impl_->node[key];
  std::vector<double> v;
  if (!ConvertList(n, &v)) {
    impl_->state->errors.push_back(MarkText(impl_->state->file, n.Mark()) + ": key '" + full +
                                   "' must be a list of finite numbers, got " + Scalar(n));
    return;
  }
  *value = v;
}

void Section::Get(const std::string& key, std::vector<std::string>* value) {
  const std::string full = Join(impl_->path, key);
  impl_->state->used.insert(full);
  if (!Has(key)) return;
  const YAML::Node n = impl_->node[key];
  std::vector<std::string> v;
  if (!ConvertList(n, &v)) {
    impl_->state->errors.push_back(MarkText(impl_->state->file, n.Mark()) + ": key '" + full +
                                   "' must be a list of strings, got " + Scalar(n));
    return;
  }
  *value = v;
}

void Section::Skip(const std::string& key) { impl_->state->used.insert(Join(impl_->path, key)); }

std::string Section::Dump(const std::string& key) const {
  if (!Has(key)) return "";
  YAML::Emitter out;
  out << impl_->node[key];
  return out.c_str();
}

std::string Section::Where(const std::string& key) const {
  if (key.empty() || !impl_->node.IsMap()) {
    return MarkText(impl_->state->file, impl_->node.IsDefined() ? impl_->node.Mark()
                                                                 : YAML::Mark::null_mark());
  }
  // Descend along dotted keys ("ndt.resolution").
  // yaml-cpp's Node::operator= writes into the tree; reset() rebinds the handle instead.
  YAML::Node n;
  n.reset(impl_->node);
  std::stringstream ss(key);
  std::string part;
  while (std::getline(ss, part, '.')) {
    if (!n.IsMap() || !n[part].IsDefined()) return MarkText(impl_->state->file, impl_->node.Mark());
    n.reset(n[part]);
  }
  return MarkText(impl_->state->file, n.Mark());
}

const std::string& Section::path() const { return impl_->path; }

bool Section::Validate(const std::function<bool(std::string*)>& is_valid) {
  std::string message;
  if (is_valid(&message)) return true;
  const auto colon = message.find(':');
  const std::string key = colon == std::string::npos ? "" : message.substr(0, colon);
  const bool names_key = !key.empty() && key.find(' ') == std::string::npos;
  std::string where = Where(names_key && Has(key.substr(0, key.find('.'))) ? key : "");
  std::string text = names_key ? "key '" + Join(impl_->path, key) + "'" + message.substr(colon)
                               : message;
  impl_->state->errors.push_back(where + ": " + text);
  return false;
}

namespace {
void CollectUnknown(const YAML::Node& node, const std::string& path, const std::set<std::string>& used,
                    const std::set<std::string>& sections, const std::string& file,
                    std::vector<std::string>* errors) {
  if (!node.IsMap()) return;
  for (const auto& kv : node) {
    // Found by fuzzing (corpus/config/crash-complex-key): as<std::string> threw on such a key.
    if (!kv.first.IsScalar()) {
      errors->push_back(MarkText(file, kv.first.Mark()) + ": a key of '" +
                        (path.empty() ? std::string("the top level") : path) + "' is not a string");
      continue;
    }
    const std::string key = kv.first.Scalar();
    const std::string full = Join(path, key);
    if (!used.count(full)) {
      errors->push_back(MarkText(file, kv.first.Mark()) + ": unknown key '" + full + "'");
      continue;
    }
    if (sections.count(full)) CollectUnknown(kv.second, full, used, sections, file, errors);
  }
}
}  // namespace

bool Section::Finish(std::string* error) const {
  std::vector<std::string> errors = impl_->state->errors;
  // Keys read as a whole (Get or Skip) are not descended into: a Get on a mapping already recorded
  // a type error, a Skip passes the block on to its owner.
  CollectUnknown(impl_->node, impl_->path, impl_->state->used, impl_->state->sections,
                 impl_->state->file, &errors);
  if (errors.empty()) return true;
  if (error) {
    std::string text;
    for (const auto& e : errors) text += (text.empty() ? "" : "\n") + e;
    *error = text;
  }
  return false;
}

bool Section::ok() const { return impl_->state->errors.empty(); }

}  // namespace mozard::config
