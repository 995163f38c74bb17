#include "calib/io/dataset.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <random>

#include "calib/io/errors.h"

namespace eurocalib::io {

namespace fs = std::filesystem;

DatasetLayout ScanDataset(const std::string& path) {
  std::error_code ec;
  if (!fs::is_directory(path, ec)) {
    throw FormatError(path, 0, "not a folder", "a dataset folder containing mav0/, or mav0 itself");
  }
  DatasetLayout layout;
  layout.root = path;
  const fs::path p(path);
  if (fs::is_directory(p / "mav0", ec)) {
    layout.mav0 = (p / "mav0").string();
  } else {
    // A mav0 folder itself: named mav0, or holding sensor folders.
    bool has_sensor = false;
    for (const auto& e : fs::directory_iterator(p, ec)) {
      if (e.is_directory() && (fs::exists(e.path() / "sensor.yaml") || fs::exists(e.path() / "data.csv"))) {
        has_sensor = true;
      }
    }
    if (p.filename() != "mav0" && !has_sensor) {
      throw FormatError(path, 0, "no mav0/ folder and no sensor folders",
                        "a dataset folder containing mav0/, or mav0 itself");
    }
    layout.mav0 = p.string();
  }
  const fs::path mav0(layout.mav0);
  if (fs::is_regular_file(mav0 / "body.yaml", ec)) layout.body_yaml = (mav0 / "body.yaml").string();
  for (const auto& e : fs::directory_iterator(mav0, ec)) {
    if (!e.is_directory()) continue;
    SensorFolder s;
    s.name = e.path().filename().string();
    s.path = e.path().string();
    s.has_sensor_yaml = fs::is_regular_file(e.path() / "sensor.yaml");
    s.has_data_csv = fs::is_regular_file(e.path() / "data.csv");
    s.has_data_ply = fs::is_regular_file(e.path() / "data.ply");
    s.has_data_dir = fs::is_directory(e.path() / "data");
    layout.sensors.push_back(std::move(s));
  }
  std::sort(layout.sensors.begin(), layout.sensors.end(),
            [](const SensorFolder& a, const SensorFolder& b) { return a.name < b.name; });
  return layout;
}

void WriteFileAtomic(const std::string& path, const std::string& text, bool sync) {
  const fs::path target(path);
  std::error_code ec;
  if (target.has_parent_path()) fs::create_directories(target.parent_path(), ec);
  // Unique temp name in the same folder, so rename() is atomic on the same filesystem.
  static thread_local std::mt19937_64 rng(std::random_device{}());
  const std::string tmp = (target.parent_path() / ("." + target.filename().string() + "." +
                                                   std::to_string(rng() % 1000000000) + ".tmp"))
                              .string();
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw FileError(path, errno, "cannot create temp file");
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw FileError(path, err, "write failed");
    }
    done += static_cast<size_t>(n);
  }
  // A full disk can surface only at fsync or close (delayed allocation, network filesystems).
  if (sync && ::fsync(fd) != 0 && errno != EINVAL) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw FileError(path, err, "write failed");
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw FileError(path, err, "write failed");
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw FileError(path, err, "rename failed");
  }
}

}  // namespace eurocalib::io
