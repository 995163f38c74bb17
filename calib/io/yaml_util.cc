#include "calib/io/yaml_util.h"

#include <algorithm>
#include <cmath>

namespace eurocalib::io::internal {

std::string ReadTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FormatError(path, 0, "cannot open file", "a readable file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

YAML::Node LoadYaml(const std::string& text, const std::string& path) {
  std::string clean;
  clean.reserve(text.size());
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.rfind("%YAML", 0) == 0) line.clear();
    if (line.find('\0') != std::string::npos) {
      throw FormatError(path, static_cast<int>(std::count(text.begin(), text.begin() + pos, '\n')) + 1,
                        "NUL byte in text", "a YAML text file");
    }
    clean += line;
    clean += '\n';
    pos = end + 1;
  }
  try {
    return YAML::Load(clean);
  } catch (const YAML::Exception& e) {
    throw FormatError(path, e.mark.line >= 0 ? e.mark.line + 1 : 0, "YAML syntax error: " + e.msg,
                      "valid YAML");
  }
}

std::string FormatDouble(double v) {
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof(buf), v);
  std::string s(buf, res.ptr);
  if (!std::isfinite(v)) return s;
  // YAML 1.1 readers (PyYAML, hence Kalibr) take "2e-05" for a string: keep a '.' in the mantissa.
  const size_t e = s.find('e');
  if (s.find('.') == std::string::npos) {
    if (e == std::string::npos) {
      s += ".0";
    } else {
      s.insert(e, ".0");
    }
  }
  return s;
}

std::string FormatDoubleList(const std::vector<double>& values) {
  std::string s = "[";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) s += ", ";
    s += FormatDouble(values[i]);
  }
  return s + "]";
}

void YamlReader::Fail(int line, const std::string& message, const std::string& expected) const {
  if (sink_) {
    sink_->Add(Severity::kError, path_, line, message, expected);
    return;
  }
  throw FormatError(path_, line, message, expected);
}

namespace {
bool ParseDoubleScalar(const YAML::Node& n, double* out) {
  if (!n.IsScalar()) return false;
  const std::string& s = n.Scalar();
  const char* b = s.data();
  const char* e = b + s.size();
  while (b < e && *b == ' ') ++b;
  if (b < e && *b == '+') ++b;
  auto res = std::from_chars(b, e, *out);
  return res.ec == std::errc() && res.ptr == e;
}
}  // namespace

bool YamlReader::Double(const YAML::Node& node, const std::string& key, double* out) const {
  const YAML::Node n = node[key];
  if (!ParseDoubleScalar(n, out)) {
    Fail(LineOf(n),
         key + ": '" + (n.IsScalar() ? n.Scalar() : std::string("<not a scalar>")) + "' is not a number",
         "a number");
    return false;
  }
  if (!std::isfinite(*out)) {
    Fail(LineOf(n), key + ": " + n.Scalar() + " is not finite", "a finite number");
    return false;
  }
  return true;
}

bool YamlReader::Int(const YAML::Node& node, const std::string& key, int* out) const {
  const YAML::Node n = node[key];
  double v = 0;
  if (!ParseDoubleScalar(n, &v) || v != std::floor(v) || std::fabs(v) > 1e9) {
    Fail(LineOf(n),
         key + ": '" + (n.IsScalar() ? n.Scalar() : std::string("<not a scalar>")) + "' is not an integer",
         "an integer");
    return false;
  }
  *out = static_cast<int>(v);
  return true;
}

bool YamlReader::String(const YAML::Node& node, const std::string& key, std::string* out) const {
  const YAML::Node n = node[key];
  if (!n.IsScalar()) {
    Fail(LineOf(n), key + " is not a string", "a string");
    return false;
  }
  *out = n.Scalar();
  return true;
}

bool YamlReader::DoubleList(const YAML::Node& node, const std::string& key, std::vector<double>* out,
                            int expected_size) const {
  const YAML::Node n = node[key];
  const std::string want =
      expected_size >= 0 ? "a list of " + std::to_string(expected_size) + " numbers" : "a list of numbers";
  if (!n.IsSequence()) {
    Fail(LineOf(n), key + " is not a list", want);
    return false;
  }
  std::vector<double> values;
  for (size_t i = 0; i < n.size(); ++i) {
    double v = 0;
    if (!ParseDoubleScalar(n[i], &v) || !std::isfinite(v)) {
      Fail(LineOf(n[i]),
           key + "[" + std::to_string(i) + "]: '" +
               (n[i].IsScalar() ? n[i].Scalar() : std::string("<not a scalar>")) + "' is not a finite number",
           want);
      return false;
    }
    values.push_back(v);
  }
  if (expected_size >= 0 && static_cast<int>(values.size()) != expected_size) {
    Fail(LineOf(n), key + " has " + std::to_string(values.size()) + " entries", want);
    return false;
  }
  *out = std::move(values);
  return true;
}

}  // namespace eurocalib::io::internal
