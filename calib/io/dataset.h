// The folder layout of an ASL/EuRoC dataset: mav0/<sensor>/{sensor.yaml, data.csv|data.ply, data/}.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace eurocalib::io {

struct SensorFolder {
  std::string name;         // "cam0", "imu0", "vicon0", ...
  std::string path;         // .../mav0/<name>
  bool has_sensor_yaml = false;
  bool has_data_csv = false;
  bool has_data_ply = false;
  bool has_data_dir = false;
};

struct DatasetLayout {
  std::string root;                    // the folder given by the user
  std::string mav0;                    // resolved .../mav0
  std::optional<std::string> body_yaml;
  std::vector<SensorFolder> sensors;   // sorted by name
};

// Accepts a folder containing mav0/ or the mav0 folder itself. Throws FormatError when neither.
DatasetLayout ScanDataset(const std::string& path);

// Writes `text` to `path` atomically: a temp file in the same folder, fsync, rename. Creates
// missing parent folders. Throws FileError (errno, path) when the system refuses (full disk, ...).
// sync = false skips the fsync (~6 ms a file): for bulk files such as rendered frames, whose
// output folder only appears whole anyway.
void WriteFileAtomic(const std::string& path, const std::string& text, bool sync = true);

}  // namespace eurocalib::io
