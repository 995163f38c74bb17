#include "calib/io/csv.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numeric>

#include "calib/io/dataset.h"
#include "calib/io/yaml_util.h"

namespace eurocalib::io {
namespace {

std::vector<CsvLayout> MakeLayouts() {
  const std::vector<std::string> p = {"p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]"};
  const std::vector<std::string> q = {"q_RS_w []", "q_RS_x []", "q_RS_y []", "q_RS_z []"};
  auto cat = [](std::initializer_list<std::vector<std::string>> parts) {
    std::vector<std::string> out;
    for (const auto& part : parts) out.insert(out.end(), part.begin(), part.end());
    return out;
  };
  return {
      {CsvKind::kCamera, "camera", {"timestamp [ns]", "filename"}, ","},
      {CsvKind::kImu,
       "imu",
       {"timestamp [ns]", "w_RS_S_x [rad s^-1]", "w_RS_S_y [rad s^-1]", "w_RS_S_z [rad s^-1]",
        "a_RS_S_x [m s^-2]", "a_RS_S_y [m s^-2]", "a_RS_S_z [m s^-2]"},
       ","},
      {CsvKind::kPosition, "position", cat({{"timestamp [ns]"}, p}), ","},
      {CsvKind::kPose, "pose", cat({{"timestamp [ns]"}, p, q}), ","},
      {CsvKind::kGroundTruth, "groundtruth",
       cat({{"timestamp"},
            p,
            q,
            {"v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]", "b_w_RS_S_x [rad s^-1]",
             "b_w_RS_S_y [rad s^-1]", "b_w_RS_S_z [rad s^-1]", "b_a_RS_S_x [m s^-2]", "b_a_RS_S_y [m s^-2]",
             "b_a_RS_S_z [m s^-2]"}}),
       ", "},
      {CsvKind::kDetections, "detections", {"timestamp [ns]", "corner_id", "u [px]", "v [px]"}, ","},
  };
}

// Column name without its unit and spaces: "p_RS_R_x [m]" -> "p_RS_R_x".
std::string BareName(const std::string& column) {
  std::string s = column.substr(0, column.find('['));
  s.erase(std::remove_if(s.begin(), s.end(), [](char c) { return c == ' ' || c == '\t'; }), s.end());
  return s;
}

// Splits one line on commas, trimming spaces; returns views into `line`.
void SplitFields(const std::string& line, std::vector<std::pair<const char*, const char*>>* out) {
  out->clear();
  const char* p = line.data();
  const char* end = p + line.size();
  while (true) {
    const char* comma = std::find(p, end, ',');
    const char* b = p;
    const char* e = comma;
    while (b < e && (*b == ' ' || *b == '\t')) ++b;
    while (e > b && (e[-1] == ' ' || e[-1] == '\t')) --e;
    out->emplace_back(b, e);
    if (comma == end) break;
    p = comma + 1;
  }
}

bool ParseInt64(const char* b, const char* e, std::int64_t* v) {
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e && b != e;
}

bool ParseFiniteDouble(const char* b, const char* e, double* v) {
  if (b < e && *b == '+') ++b;
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e && b != e && std::isfinite(*v);
}

class Reporter {
 public:
  Reporter(const std::string& path, IssueSink* sink) : path_(path), sink_(sink) {}
  void Error(int line, const std::string& message, const std::string& expected) {
    if (!sink_) throw FormatError(path_, line, message, expected);
    sink_->Add(Severity::kError, path_, line, message, expected);
  }

 private:
  const std::string& path_;
  IssueSink* sink_;
};

// Reads lines of a CSV file, dropping CR; tracks 1-based line numbers.
class LineReader {
 public:
  explicit LineReader(const std::string& path) : in_(path, std::ios::binary) {
    if (!in_) throw FormatError(path, 0, "cannot open file", "a readable CSV file");
  }
  bool Next(std::string* line) {
    if (!std::getline(in_, *line)) return false;
    ++line_number_;
    if (!line->empty() && line->back() == '\r') line->pop_back();
    if (line->find('\0') != std::string::npos) line->assign("\x01binary");
    return true;
  }
  int line_number() const { return line_number_; }

 private:
  std::ifstream in_;
  int line_number_ = 0;
};

// Checks the header line of `layout`; the first `layout.columns.size()` names must match (units
// and spacing are not compared: shipped files differ in both). Extra columns are an error
// except for detections.csv, whose spec allows them.
void CheckHeader(const std::string& header, const CsvLayout& layout, Reporter* rep, size_t* num_columns) {
  const std::string expected = "header " + layout.Header();
  if (header.empty() || header[0] != '#') {
    rep->Error(1, "missing header line starting with '#'", expected);
    *num_columns = layout.columns.size();
    return;
  }
  std::vector<std::pair<const char*, const char*>> f;
  const std::string body = header.substr(1);
  SplitFields(body, &f);
  // Rows are checked against the header's count, but never fewer than the layout's, so a short
  // header cannot make rows with missing values parse.
  *num_columns = std::max(f.size(), layout.columns.size());
  const bool extra_allowed = layout.kind == CsvKind::kDetections;
  if (f.size() < layout.columns.size() || (f.size() > layout.columns.size() && !extra_allowed)) {
    rep->Error(1,
               "header has " + std::to_string(f.size()) + " columns, " + layout.name + " has " +
                   std::to_string(layout.columns.size()),
               expected);
    return;
  }
  for (size_t i = 0; i < layout.columns.size(); ++i) {
    const std::string got = BareName(std::string(f[i].first, f[i].second));
    if (got != BareName(layout.columns[i])) {
      rep->Error(1, "column " + std::to_string(i + 1) + " is '" + got + "'",
                 "'" + BareName(layout.columns[i]) + "' (" + expected + ")");
      return;
    }
  }
}

std::string RowCountMessage(size_t got, size_t want) {
  return std::to_string(got) + " fields, expected " + std::to_string(want);
}

// Splits one data row into *F and parses its leading timestamp into *T. A row with other than
// NUM_FIELDS fields or a stamp that is not an integer is reported (EXPECTED_FIELDS says what the
// row should hold) and gives false.
bool SplitTimedRow(const std::string& line, int ln, size_t num_fields, const std::string& expected_fields,
                   Reporter* rep, std::vector<std::pair<const char*, const char*>>* f, std::int64_t* t) {
  SplitFields(line, f);
  if (f->size() != num_fields) {
    rep->Error(ln, RowCountMessage(f->size(), num_fields), expected_fields);
    return false;
  }
  const auto& stamp = (*f)[0];
  if (!ParseInt64(stamp.first, stamp.second, t)) {
    rep->Error(ln, "timestamp '" + std::string(stamp.first, stamp.second) + "' is not an integer",
               "int64 nanoseconds");
    return false;
  }
  return true;
}

}  // namespace

std::string CsvLayout::Header() const {
  std::string s = "#";
  for (size_t i = 0; i < columns.size(); ++i) {
    if (i) s += header_separator;
    s += columns[i];
  }
  return s;
}

const std::vector<CsvLayout>& AllLayouts() {
  static const std::vector<CsvLayout> layouts = MakeLayouts();
  return layouts;
}

const CsvLayout& Layout(CsvKind kind) {
  for (const CsvLayout& l : AllLayouts()) {
    if (l.kind == kind) return l;
  }
  throw std::invalid_argument("unknown CsvKind");
}

void ForEachTimedRow(const std::string& path, CsvKind kind, const TimedRowFn& row, IssueSink* sink) {
  const CsvLayout& layout = Layout(kind);
  if (kind == CsvKind::kCamera) throw std::invalid_argument("use ReadCameraCsv for camera lists");
  Reporter rep(path, sink);
  LineReader reader(path);
  std::string line;
  if (!reader.Next(&line)) {
    rep.Error(0, "empty file", "header " + layout.Header());
    return;
  }
  size_t num_columns = 0;
  CheckHeader(line, layout, &rep, &num_columns);
  const size_t nv = layout.columns.size() - 1;
  std::vector<double> values(nv);
  std::vector<std::pair<const char*, const char*>> f;
  while (reader.Next(&line)) {
    const int ln = reader.line_number();
    if (line.empty()) continue;
    std::int64_t t = 0;
    if (!SplitTimedRow(line, ln, num_columns, std::to_string(num_columns) + " comma-separated fields", &rep,
                       &f, &t)) {
      continue;
    }
    bool ok = true;
    for (size_t c = 0; c < nv; ++c) {
      if (!ParseFiniteDouble(f[c + 1].first, f[c + 1].second, &values[c])) {
        rep.Error(ln,
                  "column '" + BareName(layout.columns[c + 1]) + "': '" +
                      std::string(f[c + 1].first, f[c + 1].second) + "' is not a finite number",
                  "a finite number");
        ok = false;
        break;
      }
    }
    if (ok) row(ln, t, values.data());
  }
}

TimedTable ReadTimedTable(const std::string& path, CsvKind kind, IssueSink* sink) {
  const size_t nv = Layout(kind).columns.size() - 1;
  TimedTable table;
  std::vector<double> values;  // row-major while reading
  ForEachTimedRow(
      path, kind,
      [&](int line, TimestampNs t, const double* v) {
        table.t_ns.push_back(t);
        table.line.push_back(line);
        values.insert(values.end(), v, v + nv);
      },
      sink);
  table.values = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      values.data(), static_cast<Eigen::Index>(table.t_ns.size()), static_cast<Eigen::Index>(nv));
  return table;
}

namespace {

void AppendRow(std::string* out, TimestampNs t, const double* v, Eigen::Index n, Eigen::Index stride,
               const std::string& sep) {
  char buf[32];
  auto r = std::to_chars(buf, buf + sizeof(buf), t);
  out->append(buf, r.ptr);
  for (Eigen::Index c = 0; c < n; ++c) {
    out->append(sep);
    out->append(internal::FormatDouble(v[c * stride]));
  }
  out->push_back('\n');
}

}  // namespace

void WriteTimedTable(const std::string& path, CsvKind kind, const std::vector<TimestampNs>& t_ns,
                     const Eigen::MatrixXd& values) {
  const CsvLayout& layout = Layout(kind);
  const Eigen::Index nv = static_cast<Eigen::Index>(layout.columns.size()) - 1;
  if (kind == CsvKind::kCamera || kind == CsvKind::kDetections) {
    throw std::invalid_argument("use WriteCameraCsv / WriteDetectionsCsv");
  }
  if (values.rows() != static_cast<Eigen::Index>(t_ns.size()) || values.cols() != nv) {
    throw std::invalid_argument("WriteTimedTable(" + path + "): values must be " +
                                std::to_string(t_ns.size()) + " x " + std::to_string(nv));
  }
  std::string out = layout.Header() + "\n";
  out.reserve(out.size() + t_ns.size() * (20 + 22 * nv));
  for (size_t i = 0; i < t_ns.size(); ++i) {
    AppendRow(&out, t_ns[i], values.data() + i, nv, values.rows(), ",");
  }
  WriteFileAtomic(path, out);
}

CameraList ReadCameraCsv(const std::string& path, IssueSink* sink) {
  const CsvLayout& layout = Layout(CsvKind::kCamera);
  Reporter rep(path, sink);
  LineReader reader(path);
  CameraList list;
  std::string line;
  if (!reader.Next(&line)) {
    rep.Error(0, "empty file", "header " + layout.Header());
    return list;
  }
  size_t num_columns = 0;
  CheckHeader(line, layout, &rep, &num_columns);
  std::vector<std::pair<const char*, const char*>> f;
  while (reader.Next(&line)) {
    const int ln = reader.line_number();
    if (line.empty()) continue;
    std::int64_t t = 0;
    if (!SplitTimedRow(line, ln, 2, "timestamp,filename", &rep, &f, &t)) continue;
    std::string name(f[1].first, f[1].second);
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..") {
      rep.Error(ln, "filename '" + name + "' is not a plain file name", "a file name inside data/");
      continue;
    }
    // Every command reads camera lists here, so a repeated or backward stamp is the same error
    // in validate, detect and the calibrations (a frame listed twice would be counted twice).
    // With a sink the row is kept: the validator still sees every frame and the stream's rate.
    if (!list.t_ns.empty() && t <= list.t_ns.back()) {
      rep.Error(ln,
                t == list.t_ns.back()
                    ? "duplicate timestamp " + std::to_string(t) + " (also on line " +
                          std::to_string(list.line.back()) + ")"
                    : "timestamp " + std::to_string(t) + " is earlier than the previous row's " +
                          std::to_string(list.t_ns.back()),
                "strictly increasing timestamps");
    }
    list.t_ns.push_back(t);
    list.filename.push_back(std::move(name));
    list.line.push_back(ln);
  }
  return list;
}

void WriteCameraCsv(const std::string& path, const CameraList& list) {
  if (list.t_ns.size() != list.filename.size()) {
    throw std::invalid_argument("WriteCameraCsv(" + path + "): t_ns and filename differ in length");
  }
  std::string out = Layout(CsvKind::kCamera).Header() + "\n";
  for (size_t i = 0; i < list.t_ns.size(); ++i) {
    out += std::to_string(list.t_ns[i]) + "," + list.filename[i] + "\n";
  }
  WriteFileAtomic(path, out);
}

Detections ReadDetectionsCsv(const std::string& path, IssueSink* sink) {
  // Shares the numeric reader; corner_id must be a non-negative integer.
  TimedTable table = ReadTimedTable(path, CsvKind::kDetections, sink);
  Reporter rep(path, sink);
  Detections d;
  d.t_ns.reserve(table.t_ns.size());
  d.corner_id.reserve(table.t_ns.size());
  std::vector<Eigen::Index> keep;
  for (Eigen::Index i = 0; i < table.values.rows(); ++i) {
    const double id = table.values(i, 0);
    if (id < 0 || id != std::floor(id) || id > 1e9) {
      rep.Error(table.line[i], "corner_id " + internal::FormatDouble(id) + " is not a non-negative integer",
                "an integer corner id");
      continue;
    }
    if (!d.t_ns.empty() && (table.t_ns[i] < d.t_ns.back() ||
                            (table.t_ns[i] == d.t_ns.back() && static_cast<int>(id) <= d.corner_id.back()))) {
      rep.Error(table.line[i],
                "row out of order or duplicated (timestamp " + std::to_string(table.t_ns[i]) +
                    ", corner_id " + std::to_string(static_cast<int>(id)) + ")",
                "rows sorted by timestamp then corner_id, each pair once");
      continue;
    }
    keep.push_back(i);
    d.t_ns.push_back(table.t_ns[i]);
    d.corner_id.push_back(static_cast<int>(id));
  }
  d.uv.resize(static_cast<Eigen::Index>(keep.size()), 2);
  for (size_t k = 0; k < keep.size(); ++k) d.uv.row(k) = table.values.block<1, 2>(keep[k], 1);
  return d;
}

void WriteDetectionsCsv(const std::string& path, const Detections& d) {
  const size_t n = d.t_ns.size();
  if (d.corner_id.size() != n || static_cast<size_t>(d.uv.rows()) != n) {
    throw std::invalid_argument("WriteDetectionsCsv(" + path + "): arrays differ in length");
  }
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return d.t_ns[a] != d.t_ns[b] ? d.t_ns[a] < d.t_ns[b] : d.corner_id[a] < d.corner_id[b];
  });
  std::string out = Layout(CsvKind::kDetections).Header() + "\n";
  out.reserve(out.size() + n * 50);
  char buf[64];
  for (size_t k : order) {
    // 6 decimals = 1e-6 px, far below any detector's accuracy; keeps files compact.
    std::snprintf(buf, sizeof(buf), ",%d,%.6f,%.6f\n", d.corner_id[k], d.uv(k, 0), d.uv(k, 1));
    out += std::to_string(d.t_ns[k]);
    out += buf;
  }
  WriteFileAtomic(path, out);
}

}  // namespace eurocalib::io
