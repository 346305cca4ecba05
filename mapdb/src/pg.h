#pragma once
/// \file Internal: small RAII wrappers over libpq, the PostgreSQL C API (never installed, never in
/// public headers), in the manner of sqlite.h: a result that clears itself, a connection that
/// finishes itself and keeps one prepared statement per SQL text.

#include <libpq-fe.h>

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

namespace mozard::mapdb::internal {

/// True when `location` names a PostgreSQL database (`postgresql://` or `postgres://`).
bool IsPostgresLocation(const std::string& location);
/// The location as it may be printed: a password in the URL (`user:secret@`, `password=`)
/// is replaced by `***`.
std::string RedactLocation(const std::string& location);

/// Parameters of one statement; text format except byte strings (binary).
class PgParams {
 public:
  PgParams& Add(std::int64_t v) { return Text(std::to_string(v)); }
  PgParams& Add(int v) { return Text(std::to_string(v)); }
  PgParams& Add(double v);
  PgParams& Add(const std::string& v) { return Text(v); }
  PgParams& Add(const std::vector<std::uint8_t>& v);
  PgParams& AddNull();
  int size() const { return static_cast<int>(values_.size()); }
  const char* const* values() const { return pointers_.data(); }
  const int* lengths() const { return lengths_.data(); }
  const int* formats() const { return formats_.data(); }

 private:
  PgParams& Text(std::string v);
  void Refresh();
  std::vector<std::string> values_;
  std::vector<bool> null_;
  std::vector<const char*> pointers_;
  std::vector<int> lengths_, formats_;
};

/// A query result (text format); cleared in the destructor.
class PgResult {
 public:
  PgResult() = default;
  explicit PgResult(PGresult* r) : r_(r) {}
  ~PgResult() { PQclear(r_); }
  PgResult(PgResult&& o) noexcept : r_(o.r_) { o.r_ = nullptr; }
  PgResult& operator=(PgResult&& o) noexcept {
    if (this != &o) {
      PQclear(r_);
      r_ = o.r_;
      o.r_ = nullptr;
    }
    return *this;
  }
  PgResult(const PgResult&) = delete;
  PgResult& operator=(const PgResult&) = delete;

  bool ok() const;
  PGresult* get() const { return r_; }
  int rows() const { return r_ ? PQntuples(r_) : 0; }
  bool IsNull(int row, int col) const { return PQgetisnull(r_, row, col) != 0; }
  std::int64_t Int(int row, int col) const;
  double Double(int row, int col) const;
  std::string Text(int row, int col) const;
  /// A bytea column (text format: hex), unescaped.
  std::vector<std::uint8_t> Bytes(int row, int col) const;
  /// The SQLSTATE of a failed statement ("" when none).
  std::string State() const;

 private:
  PGresult* r_ = nullptr;
};

/// Rows for one table in PostgreSQL's binary COPY format, sent by PgConnection::CopyIn in one
/// round trip. Each value is written in its column's binary form: `bigint` Int8, `integer` Int4,
/// `double precision` Float8, `bytea` and `geometry` (WKB) Bytes.
class PgCopyRows {
 public:
  /// `columns`: "table(col, col, ...)", the target of COPY ... FROM STDIN.
  explicit PgCopyRows(std::string columns);
  const std::string& columns() const { return columns_; }
  void BeginRow(int fields);
  void Int8(std::int64_t v);
  void Int4(std::int32_t v);
  void Float8(double v);
  void Bytes(const void* data, std::size_t size);
  void Null();
  std::size_t rows() const { return rows_; }
  std::size_t bytes() const { return data_.size(); }
  /// The COPY data (header, rows, trailer) to send; then Clear().
  std::string Finish();
  void Clear();

 private:
  void Be(std::uint64_t v, int bytes);
  std::string columns_;
  std::string data_;
  std::size_t rows_ = 0;
};

/// One connection; finished in the destructor.
class PgConnection {
 public:
  PgConnection() = default;
  ~PgConnection();
  PgConnection(const PgConnection&) = delete;
  PgConnection& operator=(const PgConnection&) = delete;

  /// Connects to `location` (a postgresql:// URL) with a connect timeout [s] unless the URL
  /// gives one. On failure `error` says why (libpq's message, which never contains the password).
  bool Connect(const std::string& location, int connect_timeout_s, std::string* error);
  bool connected() const { return conn_ && PQstatus(conn_) == CONNECTION_OK; }
  PGconn* get() const { return conn_; }

  /// Runs SQL without parameters (may be several statements); false with `what: message`.
  bool Exec(const std::string& sql, const std::string& what, std::string* error,
            std::string* state = nullptr);
  /// Runs one statement with parameters, prepared once per SQL text for this connection.
  /// The result is checked: on failure `error` is `what: message` and `state` the SQLSTATE.
  bool Query(const std::string& sql, const PgParams& params, const std::string& what,
             PgResult* result, std::string* error, std::string* state = nullptr);
  /// Sends `rows` with one `COPY ... FROM STDIN (FORMAT binary)` and clears them; false with
  /// `what: message` (the server names the failing row) and the SQLSTATE.
  bool CopyIn(PgCopyRows* rows, const std::string& what, std::string* error,
              std::string* state = nullptr);
  /// Forgets the prepared statements (after DDL changed a table they use, or a failed
  /// transaction); they are prepared again on next use.
  void ForgetPrepared();

 private:
  PGconn* conn_ = nullptr;
  std::unordered_map<std::string, std::string> prepared_;  ///< SQL text -> statement name
  std::int64_t next_statement_ = 0;  ///< names are never reused on one connection
};

}  // namespace mozard::mapdb::internal
