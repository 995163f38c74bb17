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
