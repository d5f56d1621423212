#include "tools/eval/eval_plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "emloc/core/file_util.h"

namespace emloc::eval {

namespace {

// A "nice" tick step (1, 2 or 5 x 10^k) giving about `target` ticks over `span`.
double TickStep(double span, int target) {
  const double raw = span / std::max(target, 1);
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    if (raw <= m * p) return m * p;
  }
  return 10.0 * p;
}

std::string TickLabel(double v, double step) {
  char buf[32];
  const int decimals = step >= 1.0 ? 0 : static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, std::abs(v) < step * 1e-6 ? 0.0 : v);
  return buf;
}

cv::Scalar Bgr(const std::array<uint8_t, 3>& rgb) { return cv::Scalar(rgb[2], rgb[1], rgb[0]); }

}  // namespace

std::array<uint8_t, 3> PlotColor(size_t index) {
  static const std::array<std::array<uint8_t, 3>, 8> kColors = {{{31, 119, 180},
                                                                 {255, 127, 14},
                                                                 {44, 160, 44},
                                                                 {214, 39, 40},
                                                                 {148, 103, 189},
                                                                 {140, 86, 75},
                                                                 {227, 119, 194},
                                                                 {127, 127, 127}}};
  return kColors[index % kColors.size()];
}

PlotSeries CdfSeries(const std::string& label, std::vector<double> values, std::array<uint8_t, 3> rgb) {
  values.erase(std::remove_if(values.begin(), values.end(), [](double v) { return !std::isfinite(v); }),
               values.end());
  std::sort(values.begin(), values.end());
  PlotSeries s;
  s.label = label;
  s.rgb = rgb;
  for (size_t i = 0; i < values.size(); ++i) {
    s.x.push_back(values[i]);
    s.y.push_back(double(i + 1) / double(values.size()));
  }
  return s;
}

bool WritePlotPng(const std::filesystem::path& path, const PlotOptions& options,
                  const std::vector<PlotSeries>& series, std::string* error) {
  double x0 = options.x_min, x1 = options.x_max, y0 = options.y_min, y1 = options.y_max;
  double dx0 = INFINITY, dx1 = -INFINITY, dy0 = INFINITY, dy1 = -INFINITY;
  size_t points = 0;
  for (const PlotSeries& s : series) {
    for (size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      dx0 = std::min(dx0, s.x[i]), dx1 = std::max(dx1, s.x[i]);
      dy0 = std::min(dy0, s.y[i]), dy1 = std::max(dy1, s.y[i]);
      ++points;
    }
  }
  if (points == 0) {
    if (error) *error = "plot " + path.string() + ": no finite point to draw";
    return false;
  }
  if (std::isnan(x0)) x0 = dx0;
  if (std::isnan(x1)) x1 = dx1;
  if (std::isnan(y0)) y0 = dy0;
  if (std::isnan(y1)) y1 = dy1;
  if (!(x1 > x0)) x1 = x0 + 1.0;
  if (!(y1 > y0)) y1 = y0 + 1.0;

  const int w = std::max(options.width, 200), h = std::max(options.height, 150);
  const int left = 80, right = 20, top = 58, bottom = 60;
  int pw = w - left - right, ph = h - top - bottom;
  if (options.equal_aspect) {
    const double scale = std::min(pw / (x1 - x0), ph / (y1 - y0));
    pw = static_cast<int>((x1 - x0) * scale);
    ph = static_cast<int>((y1 - y0) * scale);
  }
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](double x, double y) {
    return cv::Point(left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * pw)),
                     top + ph - static_cast<int>(std::lround((y - y0) / (y1 - y0) * ph)));
  };
  const cv::Scalar black(0, 0, 0), grey(220, 220, 220);
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  // Grid, ticks and labels.
  const double xs = TickStep(x1 - x0, 8), ys = TickStep(y1 - y0, 6);
  for (double x = std::ceil(x0 / xs) * xs; x <= x1 + 1e-9 * xs; x += xs) {
    cv::line(img, px(x, y0), px(x, y1), grey, 1);
    const std::string t = TickLabel(x, xs);
    cv::putText(img, t, px(x, y0) + cv::Point(-4 * static_cast<int>(t.size()), 20), font, 0.45, black, 1,
                cv::LINE_AA);
  }
  for (double y = std::ceil(y0 / ys) * ys; y <= y1 + 1e-9 * ys; y += ys) {
    cv::line(img, px(x0, y), px(x1, y), grey, 1);
    const std::string t = TickLabel(y, ys);
    cv::putText(img, t, px(x0, y) + cv::Point(-10 - 9 * static_cast<int>(t.size()), 5), font, 0.45, black, 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, px(x0, y1), px(x1, y0), black, 1);
  cv::putText(img, options.title, cv::Point(left, 24), font, 0.6, black, 1, cv::LINE_AA);
  cv::putText(img, options.x_label, cv::Point(left + pw / 2 - 4 * static_cast<int>(options.x_label.size()), h - 15),
              font, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, options.y_label, cv::Point(5, top - 8), font, 0.5, black, 1, cv::LINE_AA);

  for (const PlotSeries& s : series) {
    const cv::Scalar c = Bgr(s.rgb);
    bool have_prev = false;
    cv::Point prev;
    for (size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        have_prev = false;
        continue;
      }
      const cv::Point p = px(std::clamp(s.x[i], x0, x1), std::clamp(s.y[i], y0, y1));
      if (s.lines && have_prev) cv::line(img, prev, p, c, 2, cv::LINE_AA);
      if (s.markers) cv::circle(img, p, 3, c, cv::FILLED, cv::LINE_AA);
      prev = p;
      have_prev = true;
    }
  }
  // Legend, top right inside the plot.
  int ly = top + 20;
  for (const PlotSeries& s : series) {
    if (s.label.empty()) continue;
    const int lx = left + pw - 12 - 8 * static_cast<int>(s.label.size()) - 30;
    cv::line(img, cv::Point(lx, ly - 5), cv::Point(lx + 22, ly - 5), Bgr(s.rgb), 3, cv::LINE_AA);
    cv::putText(img, s.label, cv::Point(lx + 28, ly), font, 0.45, black, 1, cv::LINE_AA);
    ly += 20;
  }
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) {
    if (error) *error = "plot " + path.string() + ": PNG encoding failed";
    return false;
  }
  return core::WriteFileAtomically(path, std::string(png.begin(), png.end()), error);
}

}  // namespace emloc::eval
