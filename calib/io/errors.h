// Errors and problem reports that name the file, the line and what was expected.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace eurocalib::io {

// Thrown by every reader on malformed input. what() reads
// "path:line: message (expected ...)"; line is 0 when the problem is not tied to one line.
class FormatError : public std::runtime_error {
 public:
  FormatError(std::string path, int line, std::string message, std::string expected = "");
  const std::string& path() const { return path_; }
  int line() const { return line_; }
  const std::string& message() const { return message_; }
  const std::string& expected() const { return expected_; }

 private:
  std::string path_;
  int line_;
  std::string message_;
  std::string expected_;
};

// Thrown when the system refuses a file operation (no space left, permission denied, ...).
// what() reads "path: what failed: strerror(errno)"; Python sees OSError(errno, strerror, path).
class FileError : public std::runtime_error {
 public:
  FileError(std::string path, int error_number, const std::string& what_failed);
  const std::string& path() const { return path_; }
  int error_number() const { return error_number_; }

 private:
  std::string path_;
  int error_number_;
};

enum class Severity { kError, kWarning };

struct Issue {
  Severity severity = Severity::kError;
  std::string path;
  int line = 0;  // 1-based; 0 = whole file
  std::string message;
  std::string expected;
  std::string Format() const;  // "path:line: message (expected ...)"
};

// Collects issues instead of throwing, for the validator. Readers given a sink report each bad
// row and go on; readers given none throw FormatError at the first problem.
class IssueSink {
 public:
  void Add(Severity severity, const std::string& path, int line, const std::string& message,
           const std::string& expected = "");
  const std::vector<Issue>& issues() const { return issues_; }
  int num_errors() const;
  // Emits the "N more problems" line of the file in progress; call before reading issues().
  void Flush();
  // Past this many issues for one file the rest are counted, not stored, so a garbage file of
  // a million rows cannot flood the report.
  static constexpr int kMaxIssuesPerFile = 50;

 private:
  std::vector<Issue> issues_;
  std::string last_path_;
  int issues_in_last_path_ = 0;
  int suppressed_ = 0;
};

}  // namespace eurocalib::io
