// Private to calib/io: yaml-cpp with the quirks of ASL/OpenCV files, and number formatting.
#pragma once

#include <charconv>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "calib/io/errors.h"

namespace eurocalib::io::internal {

std::string ReadTextFile(const std::string& path);  // throws FormatError

// Parses YAML text after blanking OpenCV's "%YAML:1.0" directive (strict parsers reject it;
// blanking keeps line numbers) and CRs. Throws FormatError with the parser's line.
YAML::Node LoadYaml(const std::string& text, const std::string& path);

inline int LineOf(const YAML::Node& node) { return node.Mark().line >= 0 ? node.Mark().line + 1 : 0; }

// Shortest text that reads back as the same double (std::to_chars round trip), with a ".0"
// for integral values so the file keeps looking like the shipped ones ("1.0", not "1").
std::string FormatDouble(double v);
std::string FormatDoubleList(const std::vector<double>& values);  // "[a, b, c]"

// Reads helpers: on a problem, report to sink (if any) or throw. Return false on a problem.
class YamlReader {
 public:
  YamlReader(std::string path, IssueSink* sink) : path_(std::move(path)), sink_(sink) {}
  void Fail(int line, const std::string& message, const std::string& expected = "") const;
  bool Double(const YAML::Node& node, const std::string& key, double* out) const;
  bool Int(const YAML::Node& node, const std::string& key, int* out) const;
  bool String(const YAML::Node& node, const std::string& key, std::string* out) const;
  bool DoubleList(const YAML::Node& node, const std::string& key, std::vector<double>* out,
                  int expected_size = -1) const;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  IssueSink* sink_;
};

}  // namespace eurocalib::io::internal
