#include "calib/io/ply.h"

#include <charconv>
#include <cmath>
#include <sstream>

#include "calib/io/dataset.h"
#include "calib/io/yaml_util.h"

namespace eurocalib::io {
namespace {

std::vector<std::string> Tokens(const std::string& line) {
  std::istringstream ss(line);
  std::vector<std::string> t;
  std::string w;
  while (ss >> w) t.push_back(w);
  return t;
}

}  // namespace

PointCloud ReadPly(const std::string& path) {
  const std::string text = internal::ReadTextFile(path);
  std::istringstream in(text);
  std::string line;
  int ln = 0;
  auto next = [&](std::string* l) {
    if (!std::getline(in, *l)) return false;
    ++ln;
    if (!l->empty() && l->back() == '\r') l->pop_back();
    return true;
  };
  if (!next(&line) || line != "ply") throw FormatError(path, 1, "not a PLY file", "first line 'ply'");
  PointCloud cloud;
  long num_vertices = -1;
  bool in_vertex = false;
  bool format_ok = false;
  while (true) {
    if (!next(&line)) throw FormatError(path, ln, "header not terminated", "'end_header'");
    const auto t = Tokens(line);
    if (t.empty()) continue;
    if (t[0] == "end_header") break;
    if (t[0] == "format") {
      if (t.size() < 2 || t[1] != "ascii") {
        throw FormatError(path, ln, "unsupported PLY format '" + line + "'", "format ascii 1.0");
      }
      format_ok = true;
    } else if (t[0] == "comment" || t[0] == "obj_info") {
      cloud.comments.push_back(
          line.substr(line.find(' ') == std::string::npos ? line.size() : line.find(' ') + 1));
    } else if (t[0] == "element") {
      if (t.size() != 3) throw FormatError(path, ln, "malformed element line", "element NAME COUNT");
      in_vertex = t[1] == "vertex";
      if (in_vertex) {
        long n = -1;
        auto r = std::from_chars(t[2].data(), t[2].data() + t[2].size(), n);
        if (r.ec != std::errc() || n < 0)
          throw FormatError(path, ln, "bad vertex count '" + t[2] + "'", "a non-negative integer");
        num_vertices = n;
      } else if (t[2] != "0") {
        throw FormatError(path, ln, "element '" + t[1] + "' is not supported",
                          "only a vertex element (faces: count 0)");
      }
    } else if (t[0] == "property") {
      if (in_vertex) {
        if (t.size() != 3 || t[1] == "list") {
          throw FormatError(path, ln, "unsupported vertex property '" + line + "'", "property TYPE NAME");
        }
        cloud.property_names.push_back(t[2]);
      }
    } else {
      throw FormatError(path, ln, "unknown header line '" + line + "'", "a PLY header keyword");
    }
  }
  if (!format_ok) throw FormatError(path, ln, "no format line", "format ascii 1.0");
  if (num_vertices < 0) throw FormatError(path, ln, "no vertex element", "element vertex N");
  if (cloud.property_names.size() < 3 || cloud.property_names[0] != "x" || cloud.property_names[1] != "y" ||
      cloud.property_names[2] != "z") {
    throw FormatError(path, ln, "vertex properties do not start with x y z", "property float x/y/z first");
  }
  const size_t np = cloud.property_names.size();
  cloud.vertices.resize(num_vertices, static_cast<Eigen::Index>(np));
  for (long i = 0; i < num_vertices; ++i) {
    if (!next(&line)) {
      throw FormatError(path, ln + 1, "file ends after " + std::to_string(i) + " vertices",
                        std::to_string(num_vertices) + " vertex lines");
    }
    const auto t = Tokens(line);
    if (t.size() != np) {
      throw FormatError(path, ln, std::to_string(t.size()) + " values",
                        std::to_string(np) + " values per vertex");
    }
    for (size_t c = 0; c < np; ++c) {
      double v = 0;
      const char* b = t[c].data();
      if (*b == '+') ++b;
      auto r = std::from_chars(b, t[c].data() + t[c].size(), v);
      if (r.ec != std::errc() || r.ptr != t[c].data() + t[c].size() || !std::isfinite(v)) {
        throw FormatError(path, ln, "'" + t[c] + "' is not a finite number", "a number");
      }
      cloud.vertices(i, static_cast<Eigen::Index>(c)) = v;
    }
  }
  return cloud;
}

void WritePly(const std::string& path, const PointCloud& cloud) {
  if (static_cast<size_t>(cloud.vertices.cols()) != cloud.property_names.size()) {
    throw std::invalid_argument("WritePly(" + path + "): property_names and vertex columns differ");
  }
  std::string out = "ply\nformat ascii 1.0\n";
  for (const auto& c : cloud.comments) out += "comment " + c + "\n";
  out += "element vertex " + std::to_string(cloud.vertices.rows()) + "\n";
  for (const auto& n : cloud.property_names) out += "property double " + n + "\n";
  out += "end_header\n";
  for (Eigen::Index i = 0; i < cloud.vertices.rows(); ++i) {
    for (Eigen::Index c = 0; c < cloud.vertices.cols(); ++c) {
      if (c) out += ' ';
      out += internal::FormatDouble(cloud.vertices(i, c));
    }
    out += '\n';
  }
  WriteFileAtomic(path, out);
}

}  // namespace eurocalib::io
