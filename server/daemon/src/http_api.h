#pragma once
/// \file The HTTP API of mozardd (docs/api.md) over a LocalizationService. cpp-httplib stays in
/// the .cpp file.

#include <memory>
#include <string>

#include "service.h"

namespace mozard::daemon {

class ApiServer {
 public:
  /// `token` empty: write endpoints answer 403.
  ApiServer(LocalizationService* service, std::string token);
  ~ApiServer();
  ApiServer(const ApiServer&) = delete;
  ApiServer& operator=(const ApiServer&) = delete;

  /// Binds (port 0: any free port). Returns the bound port, or -1 with a message.
  int Bind(const std::string& address, int port, std::string* error);
  /// Serves until Stop(); returns after the in-flight requests finished.
  void Run();
  /// Thread safe, also from a signal-handling thread.
  void Stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mozard::daemon
