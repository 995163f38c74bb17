// data.csv files of an ASL/EuRoC dataset and our detections.csv (data_specs/csv.md).
//
// Timestamps are parsed straight into int64 nanoseconds (never through a double). Values land
// in column-major Eigen matrices, one row per CSV row, so Python sees numpy arrays, not rows.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/core/time.h"
#include "calib/io/errors.h"

namespace eurocalib::io {

enum class CsvKind {
  kCamera,       // #timestamp [ns],filename
  kImu,          // w_RS_S xyz [rad s^-1], a_RS_S xyz [m s^-2]
  kPosition,     // leica0: p_RS_R xyz [m]
  kPose,         // vicon0: p_RS_R xyz [m], q_RS wxyz
  kGroundTruth,  // state_groundtruth_estimate0: p, q wxyz, v, b_w, b_a
  kDetections,   // ours: corner_id, u [px], v [px] (further columns allowed)
};

struct CsvLayout {
  CsvKind kind;
  std::string name;                  // "imu", "pose", ... as in data_specs/csv/*.json
  std::vector<std::string> columns;  // header names with units, timestamp first
  std::string header_separator;      // "," or ", " (the ground truth file uses ", ")
  std::string Header() const;        // "#" + columns joined
};
const CsvLayout& Layout(CsvKind kind);
const std::vector<CsvLayout>& AllLayouts();

// A time-stamped numeric table: t_ns[i] and values.row(i) come from one CSV row.
struct TimedTable {
  std::vector<TimestampNs> t_ns;
  Eigen::MatrixXd values;  // rows x (columns - 1)
  std::vector<int> line;   // 1-based source line of each row (for messages)
};

// Reads a numeric data.csv of the given kind. With `sink`, bad rows are reported and skipped;
// without, the first problem throws FormatError. Checks the header, the column count of every
// row, numbers (no NaN/inf) and int64 timestamps; ordering is the validator's job.
TimedTable ReadTimedTable(const std::string& path, CsvKind kind, IssueSink* sink = nullptr);
// The same reading and checks, streamed: `row(line, t_ns, values)` is called for every good row
// in file order with the row's (columns - 1) values, so a file of hours is never held whole.
// An exception thrown by `row` (e.g. an interrupt) propagates.
using TimedRowFn = std::function<void(int line, TimestampNs t_ns, const double* values)>;
void ForEachTimedRow(const std::string& path, CsvKind kind, const TimedRowFn& row, IssueSink* sink = nullptr);
// Writes rows with full double precision, LF line endings, the layout's header. Atomic.
void WriteTimedTable(const std::string& path, CsvKind kind, const std::vector<TimestampNs>& t_ns,
                     const Eigen::MatrixXd& values);

struct CameraList {
  std::vector<TimestampNs> t_ns;
  std::vector<std::string> filename;  // relative to <sensor>/data/
  std::vector<int> line;
};
// Timestamps must increase strictly: a duplicate or a step back is a FormatError naming the line
// (with `sink`: reported, and the row kept).
CameraList ReadCameraCsv(const std::string& path, IssueSink* sink = nullptr);
void WriteCameraCsv(const std::string& path, const CameraList& list);

// Target corners, one row per corner, sorted by (timestamp, corner_id).
struct Detections {
  std::vector<TimestampNs> t_ns;
  std::vector<int> corner_id;
  Eigen::MatrixX2d uv;  // px, centre of the top-left pixel at (0, 0)
};
Detections ReadDetectionsCsv(const std::string& path, IssueSink* sink = nullptr);
void WriteDetectionsCsv(const std::string& path, const Detections& detections);

}  // namespace eurocalib::io
