#pragma once

// Small summary statistics shared by the libraries and the evaluation tool.

#include <vector>

namespace emloc::core {

// Median (mean of the two middle values for even sizes); NaN when empty.
double Median(std::vector<double> values);

// The q-quantile (q in [0, 1]) with linear interpolation between order statistics (type 7 of
// Hyndman & Fan, numpy's default): Quantile(v, 0.5) == Median(v). NaN when empty.
double Quantile(std::vector<double> values, double q);

}  // namespace emloc::core
