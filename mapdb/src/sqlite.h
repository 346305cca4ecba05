#pragma once
/// \file Internal: small RAII wrappers over the SQLite3 C API (never installed, never in public
/// headers). A Statement finalizes itself; a Transaction rolls back in its destructor unless it was
/// committed (as SQLiteCpp's Transaction does).

#include <sqlite3.h>

#include <cstdint>
#include <string>
#include <vector>

namespace mozard::mapdb::internal {

/// "what: sqlite message (code)".
std::string SqliteError(sqlite3* db, const std::string& what);

/// Runs one or more SQL statements without results.
bool Exec(sqlite3* db, const std::string& sql, std::string* error);

class Statement {
 public:
  Statement() = default;
  Statement(sqlite3* db, const std::string& sql, std::string* error) { Prepare(db, sql, error); }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  bool Prepare(sqlite3* db, const std::string& sql, std::string* error);
  bool ok() const { return stmt_ != nullptr; }
  sqlite3_stmt* get() const { return stmt_; }

  /// Resets and clears the bindings (ready for the next use).
  void Reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
  // Bind indexes start at 1.
  void Bind(int i, std::int64_t v) { sqlite3_bind_int64(stmt_, i, v); }
  void Bind(int i, int v) { sqlite3_bind_int64(stmt_, i, v); }
  void Bind(int i, double v) { sqlite3_bind_double(stmt_, i, v); }
  void Bind(int i, const std::string& v) {
    sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  }
  void Bind(int i, const std::vector<std::uint8_t>& v) {
    sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  }
  void BindNull(int i) { sqlite3_bind_null(stmt_, i); }

  /// SQLITE_ROW, SQLITE_DONE or an error code.
  int Step() { return sqlite3_step(stmt_); }
  /// Steps a statement without result rows; false with a message on failure. Resets it.
  bool Run(sqlite3* db, const std::string& what, std::string* error);

  std::int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  double Double(int col) const { return sqlite3_column_double(stmt_, col); }
  bool IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
  std::string Text(int col) const {
    const unsigned char* t = sqlite3_column_text(stmt_, col);
    return t ? std::string(reinterpret_cast<const char*>(t),
                           static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col)))
             : std::string();
  }
  const std::uint8_t* Blob(int col, std::size_t* size) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    *size = static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col));
    return static_cast<const std::uint8_t*>(p);
  }

 private:
  sqlite3_stmt* stmt_ = nullptr;
};

/// BEGIN [IMMEDIATE] ... COMMIT; the destructor rolls back an uncommitted transaction.
class Transaction {
 public:
  explicit Transaction(sqlite3* db) : db_(db) {}
  ~Transaction() { Rollback(); }
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  /// IMMEDIATE takes the write lock now (waiting up to the busy timeout), so a writer never fails
  /// half-way because another one got there first. Returns the SQLite code on failure via `code`.
  bool Begin(bool immediate, std::string* error, int* code = nullptr);
  bool Commit(std::string* error, int* code = nullptr);
  void Rollback();
  bool active() const { return active_; }

 private:
  sqlite3* db_;
  bool active_ = false;
};

}  // namespace mozard::mapdb::internal
