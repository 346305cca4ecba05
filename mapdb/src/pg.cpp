#include "pg.h"

#include <algorithm>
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

// ---- PgCopyRows

namespace {
// The binary COPY signature, flags and header extension length (PostgreSQL's COPY docs).
constexpr char kCopyHeader[19] = {'P', 'G', 'C', 'O', 'P', 'Y', '\n', '\377', '\r', '\n', '\0',
                                  0, 0, 0, 0, 0, 0, 0, 0};
}  // namespace

PgCopyRows::PgCopyRows(std::string columns) : columns_(std::move(columns)) { Clear(); }

void PgCopyRows::Clear() {
  data_.assign(kCopyHeader, sizeof(kCopyHeader));
  rows_ = 0;
}

void PgCopyRows::Be(std::uint64_t v, int bytes) {
  for (int i = bytes - 1; i >= 0; --i) data_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

void PgCopyRows::BeginRow(int fields) {
  Be(static_cast<std::uint16_t>(fields), 2);
  ++rows_;
}

void PgCopyRows::Int8(std::int64_t v) {
  Be(8, 4);
  Be(static_cast<std::uint64_t>(v), 8);
}

void PgCopyRows::Int4(std::int32_t v) {
  Be(4, 4);
  Be(static_cast<std::uint32_t>(v), 4);
}

void PgCopyRows::Float8(double v) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof(bits));
  Be(8, 4);
  Be(bits, 8);
}

void PgCopyRows::Bytes(const void* data, std::size_t size) {
  Be(static_cast<std::uint32_t>(size), 4);
  data_.append(static_cast<const char*>(data), size);
}

void PgCopyRows::Null() { Be(0xffffffffu, 4); }

std::string PgCopyRows::Finish() {
  std::string out = std::move(data_);
  out.append("\xff\xff", 2);  // trailer: a field count of -1
  Clear();
  return out;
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

bool PgConnection::CopyIn(PgCopyRows* rows, const std::string& what, std::string* error,
                          std::string* state) {
  const std::string sql = "COPY " + rows->columns() + " FROM STDIN (FORMAT binary)";
  const std::string data = rows->Finish();
  PgResult start(PQexec(conn_, sql.c_str()));
  if (PQresultStatus(start.get()) != PGRES_COPY_IN) {
    if (state) *state = start.State();
    if (error) *error = what + ": " + Trimmed(PQerrorMessage(conn_));
    return false;
  }
  // In blocking mode PQputCopyData sends what its buffer holds and returns 1, or -1 when the
  // connection failed; PQputCopyEnd then makes the server check and insert every row.
  bool sent = true;
  constexpr std::size_t kChunk = 1 << 20;
  for (std::size_t at = 0; sent && at < data.size(); at += kChunk) {
    const std::size_t n = std::min(kChunk, data.size() - at);
    sent = PQputCopyData(conn_, data.data() + at, static_cast<int>(n)) == 1;
  }
  std::string message = sent ? "" : Trimmed(PQerrorMessage(conn_));
  // End the COPY in any case (with an error message when sending failed, so the server rolls
  // the statement back); -1 means the connection is gone.
  if (PQputCopyEnd(conn_, sent ? nullptr : "the client failed sending the rows") != 1) {
    if (sent) message = Trimmed(PQerrorMessage(conn_));
    sent = false;
  }
  bool ok = sent;
  // The COPY's result, then the null that ends it.
  for (PGresult* r = PQgetResult(conn_); r; r = PQgetResult(conn_)) {
    PgResult result(r);
    const ExecStatusType s = PQresultStatus(r);
    if (s == PGRES_COPY_IN || s == PGRES_COPY_OUT || PQstatus(conn_) == CONNECTION_BAD) {
      if (ok || message.empty()) message = Trimmed(PQerrorMessage(conn_));
      ok = false;
      break;  // the connection cannot finish the COPY: it is unusable
    }
    if (!result.ok()) {
      if (ok && state) *state = result.State();
      if (ok) message = Trimmed(PQresultErrorMessage(r));
      ok = false;
    }
  }
  if (!ok && error) *error = what + ": " + message;
  return ok;
}

void PgConnection::ForgetPrepared() {
  PgResult ignored(PQexec(conn_, "DEALLOCATE ALL"));  // fails only in an aborted transaction
  prepared_.clear();
}

}  // namespace mozard::mapdb::internal
