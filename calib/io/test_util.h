// Test helpers for calib/io: where the real data is, and scratch folders.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <gtest/gtest.h>

namespace eurocalib::io::testing {

// ../shared/data, or "" (the test then calls GTEST_SKIP naming the path).
inline std::string SharedData() {
  const char* env = std::getenv("EUROCALIB_SHARED_DATA");
  const std::string path = env ? env : "../shared/data";
  return std::filesystem::is_directory(path) ? path : "";
}

#define EUROCALIB_REQUIRE_SHARED_DATA(var)                        \
  const std::string var = ::eurocalib::io::testing::SharedData(); \
  if (var.empty()) GTEST_SKIP() << "real data not found (set EUROCALIB_SHARED_DATA to ../shared/data)"

inline std::string ScratchDir(const std::string& name) {
  std::mt19937_64 rng(std::random_device{}());
  const auto dir = std::filesystem::temp_directory_path() /
                   ("eurocalib_" + name + "_" + std::to_string(rng() % 100000000));
  std::filesystem::create_directories(dir);
  return dir.string();
}

inline void WriteText(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

inline std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace eurocalib::io::testing
