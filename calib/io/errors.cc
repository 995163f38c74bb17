#include "calib/io/errors.h"

#include <cstring>

namespace eurocalib::io {
namespace {

std::string FormatLocation(const std::string& path, int line, const std::string& message,
                           const std::string& expected) {
  std::string s = path;
  if (line > 0) s += ":" + std::to_string(line);
  s += ": " + message;
  if (!expected.empty()) s += " (expected " + expected + ")";
  return s;
}

}  // namespace

FormatError::FormatError(std::string path, int line, std::string message, std::string expected)
    : std::runtime_error(FormatLocation(path, line, message, expected)),
      path_(std::move(path)),
      line_(line),
      message_(std::move(message)),
      expected_(std::move(expected)) {}

FileError::FileError(std::string path, int error_number, const std::string& what_failed)
    : std::runtime_error(path + ": " + what_failed + ": " + std::strerror(error_number)),
      path_(std::move(path)),
      error_number_(error_number) {}

std::string Issue::Format() const { return FormatLocation(path, line, message, expected); }

void IssueSink::Add(Severity severity, const std::string& path, int line, const std::string& message,
                    const std::string& expected) {
  if (path != last_path_) {
    if (suppressed_ > 0) {
      issues_.push_back({Severity::kError, last_path_, 0,
                         std::to_string(suppressed_) + " more problems in this file not listed", ""});
    }
    last_path_ = path;
    issues_in_last_path_ = 0;
    suppressed_ = 0;
  }
  if (issues_in_last_path_ >= kMaxIssuesPerFile) {
    ++suppressed_;
    return;
  }
  ++issues_in_last_path_;
  issues_.push_back({severity, path, line, message, expected});
}

void IssueSink::Flush() {
  if (suppressed_ > 0) {
    issues_.push_back({Severity::kError, last_path_, 0,
                       std::to_string(suppressed_) + " more problems in this file not listed", ""});
    suppressed_ = 0;
  }
  last_path_.clear();
  issues_in_last_path_ = 0;
}

int IssueSink::num_errors() const {
  int n = 0;
  for (const Issue& i : issues_) n += i.severity == Severity::kError;
  return n;
}

}  // namespace eurocalib::io
