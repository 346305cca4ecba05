#include "sqlite.h"

namespace mozard::mapdb::internal {

std::string SqliteError(sqlite3* db, const std::string& what) {
  const int code = db ? sqlite3_extended_errcode(db) : SQLITE_ERROR;
  return what + ": " + (db ? sqlite3_errmsg(db) : "no database") + " (sqlite code " +
         std::to_string(code) + ")";
}

bool Exec(sqlite3* db, const std::string& sql, std::string* error) {
  char* message = nullptr;
  if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
    if (error) {
      *error = std::string(message ? message : "unknown error") + " (sqlite code " +
               std::to_string(sqlite3_extended_errcode(db)) + ") in: " + sql.substr(0, 80);
    }
    sqlite3_free(message);
    return false;
  }
  return true;
}

bool Statement::Prepare(sqlite3* db, const std::string& sql, std::string* error) {
  sqlite3_finalize(stmt_);
  stmt_ = nullptr;
  if (sqlite3_prepare_v3(db, sql.c_str(), static_cast<int>(sql.size()), SQLITE_PREPARE_PERSISTENT,
                         &stmt_, nullptr) != SQLITE_OK) {
    if (error) *error = SqliteError(db, "preparing '" + sql.substr(0, 60) + "'");
    sqlite3_finalize(stmt_);
    stmt_ = nullptr;
    return false;
  }
  return true;
}

bool Statement::Run(sqlite3* db, const std::string& what, std::string* error) {
  const int rc = Step();
  const bool ok = rc == SQLITE_DONE || rc == SQLITE_ROW;
  if (!ok && error) *error = SqliteError(db, what);
  Reset();
  return ok;
}

bool Transaction::Begin(bool immediate, std::string* error, int* code) {
  const int rc =
      sqlite3_exec(db_, immediate ? "BEGIN IMMEDIATE" : "BEGIN", nullptr, nullptr, nullptr);
  if (code) *code = rc;
  if (rc != SQLITE_OK) {
    if (error) *error = SqliteError(db_, "starting a transaction");
    return false;
  }
  active_ = true;
  return true;
}

bool Transaction::Commit(std::string* error, int* code) {
  const int rc = sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr);
  if (code) *code = rc;
  if (rc != SQLITE_OK) {
    if (error) *error = SqliteError(db_, "committing");
    Rollback();
    return false;
  }
  active_ = false;
  return true;
}

void Transaction::Rollback() {
  if (!active_) return;
  active_ = false;
  if (!sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

}  // namespace mozard::mapdb::internal
