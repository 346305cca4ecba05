#pragma once
/// \file Reading options structs from YAML with errors that name the file, the line and the key.
///
/// A module exposes `bool ReadOptions(config::Section& section, FooOptions* options)` that calls
/// `section.Get(...)` once per key and `section.Validate(...)` with the struct's `IsValid`. The
/// caller then calls `Finish()` on the root: any key nobody read is reported as unknown.
///
///   config::Section root;
///   if (!config::Section::LoadFile("config/curbstones.yaml", &root, &error)) ...
///   auto s = root.Child("curbstones");
///   ReadOptions(s, &options);
///   if (!root.Finish(&error)) { /* "config/curbstones.yaml:12:3: unknown key 'curbstones.ndt.reslution'" */ }
///
/// Validation convention: `IsValid(std::string* error)` writes errors of the form
/// "<key>: <what is wrong>", where <key> is the YAML key inside the section (dots for nesting);
/// `Validate()` then adds the file and line of that key.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace mozard::config {

class Section {
 public:
  Section();
  ~Section();
  Section(const Section&);
  Section& operator=(const Section&);

  /// Parses a YAML file. False with a message naming the file and line on a syntax error.
  static bool LoadFile(const std::string& path, Section* root, std::string* error);
  /// Parses YAML text; `source_name` stands for the file name in messages.
  static bool LoadString(const std::string& yaml, const std::string& source_name, Section* root,
                         std::string* error);

  /// True when the key is present in this mapping.
  bool Has(const std::string& key) const;
  /// The keys of this mapping, in file order.
  std::vector<std::string> Keys() const;
  /// The nested mapping under `key` (an empty section when absent; an error when not a mapping).
  Section Child(const std::string& key);

  /// Reads an optional key: absent keeps `*value`; present with a wrong type records an error.
  void Get(const std::string& key, double* value);
  void Get(const std::string& key, float* value);
  void Get(const std::string& key, int* value);
  void Get(const std::string& key, std::int64_t* value);
  void Get(const std::string& key, bool* value);
  void Get(const std::string& key, std::string* value);
  void Get(const std::string& key, std::vector<double>* value);
  void Get(const std::string& key, std::vector<std::string>* value);
  /// Reads a key given in degrees into a field held in radians (absent keeps `*radians`).
  void GetDegrees(const std::string& key, double* radians);

  /// Marks a key as read without interpreting it (a plugin's block the host passes on).
  void Skip(const std::string& key);
  /// The YAML text of `key` (for passing a block on). Empty when absent.
  std::string Dump(const std::string& key) const;

  /// Runs a struct's `IsValid`; on failure records its message with the file and line of the key
  /// the message names. Returns the result of `is_valid`.
  bool Validate(const std::function<bool(std::string*)>& is_valid);

  /// "file:line:column" of `key` in this section, or of the section itself when `key` is empty.
  std::string Where(const std::string& key = "") const;
  /// The dotted path of this section from the root ("" for the root).
  const std::string& path() const;

  /// After all reads: false when any read failed or any key in the file was never read. The
  /// message lists every problem, one per line.
  bool Finish(std::string* error) const;
  /// True while no error was recorded (does not check for unknown keys).
  bool ok() const;

 private:
  struct State;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mozard::config
