#include "calib/targets/image.h"

#include <sys/stat.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace eurocalib::targets {

LoadResult LoadGreyImage(const std::string& path, GreyImage* image) {
  LoadResult r;
  struct stat st;
  if (stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
    r.status = LoadStatus::kMissing;
    r.message = path + ": no such image file";
    return r;
  }
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    raw.release();
  }
  if (raw.empty()) {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": cannot decode the image (unsupported, corrupt or truncated)";
    return r;
  }
  cv::Mat grey;
  if (raw.channels() == 1) {
    grey = raw;
  } else if (raw.channels() == 3) {
    cv::cvtColor(raw, grey, cv::COLOR_BGR2GRAY);
  } else if (raw.channels() == 4) {
    cv::cvtColor(raw, grey, cv::COLOR_BGRA2GRAY);
  } else {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": " + std::to_string(raw.channels()) + " channels (expected grey or colour)";
    return r;
  }
  image->width = grey.cols;
  image->height = grey.rows;
  image->pixels.resize(static_cast<size_t>(grey.cols) * grey.rows);
  cv::Mat out(grey.rows, grey.cols, CV_8UC1, image->pixels.data());
  if (grey.depth() == CV_8U) {
    grey.copyTo(out);
  } else if (grey.depth() == CV_16U) {
    double lo, hi;
    cv::minMaxLoc(grey, &lo, &hi);
    grey.convertTo(out, CV_8U, hi > 0 ? 255.0 / hi : 1.0);
  } else {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": pixel depth " + std::to_string(grey.depth()) + " (expected 8 or 16 bit)";
    return r;
  }
  return r;
}

}  // namespace eurocalib::targets
