#pragma once
/// \file One fuzz target = one function over a byte string (the libFuzzer contract).
///
///   MOZARD_FUZZ_TARGET(tum) { ... use data, size ...; return 0; }
///
/// Built two ways from the same source (tests/fuzz/CMakeLists.txt):
///   - by `make fuzz` (clang-15, MOZARD_FUZZ_LIBFUZZER defined): one libFuzzer binary per target,
///     the function is LLVMFuzzerTestOneInput;
///   - in the normal build: every target is registered by name in one executable,
///     mozard_fuzz_regress, that runs a target over its corpus (ctest does, per target), so a
///     crash input found by fuzzing becomes a regression test by adding it to the corpus.
/// A target checks the contracts of what it calls (an error names the file, a success gives
/// finite values, ...) with MOZARD_FUZZ_CHECK, which aborts: libFuzzer and ctest report it.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace mozard::fuzz {

using TargetFn = int (*)(const std::uint8_t* data, std::size_t size);

/// Registers a target in the regression executable.
struct Registration {
  Registration(const char* name, TargetFn fn);
};

[[noreturn]] inline void CheckFailed(const char* file, int line, const char* what) {
  std::fprintf(stderr, "%s:%d: fuzz check failed: %s\n", file, line, what);
  std::abort();
}

/// The input as a string.
inline std::string Text(const std::uint8_t* data, std::size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

/// True when `text` starts with `prefix` (errors must name the input).
inline bool StartsWith(const std::string& text, const std::string& prefix) {
  return text.compare(0, prefix.size(), prefix) == 0;
}

}  // namespace mozard::fuzz

#define MOZARD_FUZZ_CHECK(cond) \
  ((cond) ? (void)0 : ::mozard::fuzz::CheckFailed(__FILE__, __LINE__, #cond))

#ifdef MOZARD_FUZZ_LIBFUZZER
#define MOZARD_FUZZ_TARGET(name) \
  extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size)
#else
#define MOZARD_FUZZ_TARGET(name)                                                     \
  static int MozardFuzz_##name(const std::uint8_t* data, std::size_t size);         \
  static const ::mozard::fuzz::Registration mozard_fuzz_registration_##name(#name, \
                                                                              MozardFuzz_##name); \
  static int MozardFuzz_##name(const std::uint8_t* data, std::size_t size)
#endif
