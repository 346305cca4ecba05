#include "pg.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace mozard::mapdb::internal {

bool IsPostgresLocation(const std::string& location) {
  return location.rfind("postgresql://", 0) == 0 || location.rfind("postgres://", 0) == 0;
}

std::string RedactLocation(const std::string& location) {
  if (!IsPostgresLocation(location)) return location;
  std::string out = location;
  // user:password@ in the authority part.
  const std::size_t scheme = out.find("://") + 3;
  const std::size_t at = out.find('@', scheme);
  const std::size_t slash = out.find('/', scheme);
  if (at != std::string::npos && (slash == std::string::npos || at < slash)) {
    const std::size_t colon = out.find(':', scheme);
    if (colon != std::string::npos && colon < at) out.replace(colon + 1, at - colon - 1, "***");
  }
  // password=... among the query parameters.
  for (std::size_t p = out.find("password="); p != std::string::npos;
       p = out.find("password=", p + 1)) {
    if (p == 0 || (out[p - 1] != '?' && out[p - 1] != '&')) continue;
    const std::size_t start = p + 9;
    const std::size_t end = out.find('&', start);
    out.replace(start, (end == std::string::npos ? out.size() : end) - start, "***");
  }
  return out;
}

// ---- PgParams

PgParams& PgParams::Add(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return Text(buf);
}

PgParams& PgParams::Add(const std::vector<std::uint8_t>& v) {
  values_.emplace_back(reinterpret_cast<const char*>(v.data()), v.size());
  null_.push_back(false);
  formats_.push_back(1);
  Refresh();
  return *this;
}

PgParams& PgParams::AddNull() {
  values_.emplace_back();
  null_.push_back(true);
  formats_.push_back(0);
  Refresh();
  return *this;
}

PgParams& PgParams::Text(std::string v) {
  values_.push_back(std::move(v));
  null_.push_back(false);
  formats_.push_back(0);
  Refresh();
  return *this;
}

void PgParams::Refresh() {
  pointers_.resize(values_.size());
  lengths_.resize(values_.size());
  for (std::size_t i = 0; i < values_.size(); ++i) {
    pointers_[i] = null_[i] ? nullptr : values_[i].data();
    lengths_[i] = static_cast<int>(values_[i].size());
  }
}

// ---- PgResult

bool PgResult::ok() const {
  if (!r_) return false;
  const ExecStatusType s = PQresultStatus(r_);
  return s == PGRES_COMMAND_OK || s == PGRES_TUPLES_OK;
}

std::int64_t PgResult::Int(int row, int col) const {
  return std::strtoll(PQgetvalue(r_, row, col), nullptr, 10);
}

double PgResult::Double(int row, int col) const {
  return std::strtod(PQgetvalue(r_, row, col), nullptr);
}

std::string PgResult::Text(int row, int col) const {
  return std::string(PQgetvalue(r_, row, col),
                     static_cast<std::size_t>(PQgetlength(r_, row, col)));
}

std::vector<std::uint8_t> PgResult::Bytes(int row, int col) const {
  std::size_t n = 0;
  unsigned char* raw =
      PQunescapeBytea(reinterpret_cast<const unsigned char*>(PQgetvalue(r_, row, col)), &n);
  if (!raw) return {};
  std::vector<std::uint8_t> out(raw, raw + n);
  PQfreemem(raw);
  return out;
}

std::string PgResult::State() const {
  const char* s = r_ ? PQresultErrorField(r_, PG_DIAG_SQLSTATE) : nullptr;
  return s ? s : "";
}

// ---- PgConnection

namespace {
std::string Trimmed(const char* message) {
  std::string m = message ? message : "";
  while (!m.empty() && (m.back() == '\n' || m.back() == ' ')) m.pop_back();
  for (char& c : m) {
    if (c == '\n') c = ' ';
  }
  return m;
}
}  // namespace

PgConnection::~PgConnection() {
  if (conn_) PQfinish(conn_);
}

bool PgConnection::Connect(const std::string& location, int connect_timeout_s,
                           std::string* error) {
  if (conn_) PQfinish(conn_);
  prepared_.clear();
  const std::string timeout = std::to_string(connect_timeout_s);
  // The URL comes last (expand_dbname): what it says overrides the defaults before it.
  const char* keys[] = {"connect_timeout", "application_name", "dbname", nullptr};
  const char* values[] = {timeout.c_str(), "mozard", location.c_str(), nullptr};
  conn_ = PQconnectdbParams(keys, values, 1);
  if (!conn_) {
    if (error) *error = "out of memory";
    return false;
  }
  if (PQstatus(conn_) != CONNECTION_OK) {
    if (error) *error = Trimmed(PQerrorMessage(conn_));
    return false;
  }
  PQsetNoticeProcessor(conn_, [](void*, const char*) {}, nullptr);  // NOTICEs are not errors
  return true;
}

bool PgConnection::Exec(const std::string& sql, const std::string& what, std::string* error,
                        std::string* state) {
  PgResult r(PQexec(conn_, sql.c_str()));
  if (r.ok()) return true;
  if (state) *state = r.State();
  if (error) *error = what + ": " + Trimmed(PQerrorMessage(conn_));
  return false;
}

bool PgConnection::Query(const std::string& sql, const PgParams& params, const std::string& what,
                         PgResult* result, std::string* error, std::string* state) {
  auto it = prepared_.find(sql);
  if (it == prepared_.end()) {
    const std::string name = "s" + std::to_string(next_statement_++);
    PgResult p(PQprepare(conn_, name.c_str(), sql.c_str(), 0, nullptr));
    if (!p.ok()) {
      if (state) *state = p.State();
      if (error) *error = what + ": " + Trimmed(PQerrorMessage(conn_));
      return false;
    }
    it = prepared_.emplace(sql, name).first;
  }
  PgResult r(PQexecPrepared(conn_, it->second.c_str(), params.size(), params.values(),
                            params.lengths(), params.formats(), 0));
  if (!r.ok()) {
    if (state) *state = r.State();
    if (error) *error = what + ": " + Trimmed(PQerrorMessage(conn_));
    return false;
  }
  if (result) *result = std::move(r);
  return true;
}

void PgConnection::ForgetPrepared() {
  PgResult ignored(PQexec(conn_, "DEALLOCATE ALL"));  // fails only in an aborted transaction
  prepared_.clear();
}

}  // namespace mozard::mapdb::internal
