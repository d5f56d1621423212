#include "emloc/sidechannel/pose_graph.h"

#include <array>
#include <cmath>
#include <memory>
#include <sstream>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <ceres/ceres.h>

namespace emloc::sidechannel {
namespace {

// Wraps to [-pi, pi); templated so it also works on Ceres Jets (floor of a Jet keeps the
// derivative of the identity, the 2 pi step is piecewise constant).
template <typename T>
T WrapAngleT(const T& a) {
  const T two_pi(2.0 * M_PI);
  using std::floor;
  return a - two_pi * floor((a + T(M_PI)) / two_pi);
}

// Relative-pose residual between poses a = (xa, ya, ta) and b = (xb, yb, tb), measured
// z = (zx, zy, zt) = b in a's frame. The prediction is
//   h(a, b) = [ R(ta)^T (p_b - p_a) ;  tb - ta ],
// so the error is e = h(a, b) - z with the angle component wrapped to [-pi, pi) (a full turn
// of error is no error). With information Omega = L L^T (LLT, L lower), the Gaussian negative
// log-likelihood is e^T Omega e = |L^T e|^2, so the whitened residual is r = L^T e = U e with
// U = llt.matrixU(). For a switchable edge the residual is scaled by the switch s (the paper's
// linear switch function Psi(s) = s, Eq. 4), giving s^2 e^T Omega e in the cost: the link's
// information is scaled by s^2 and vanishes at s = 0.
struct RelativePoseError {
  RelativePoseError(const Pose2d& z, const Eigen::Matrix3d& sqrt_information)
      : z_(z), sqrt_information_(sqrt_information) {}

  template <typename T>
  Eigen::Matrix<T, 3, 1> Whitened(const T* a, const T* b) const {
    using std::cos;
    using std::sin;
    const T dx = b[0] - a[0];
    const T dy = b[1] - a[1];
    const T c = cos(a[2]);
    const T s = sin(a[2]);
    Eigen::Matrix<T, 3, 1> e;
    e(0) = c * dx + s * dy - T(z_.x);
    e(1) = -s * dx + c * dy - T(z_.y);
    e(2) = WrapAngleT(b[2] - a[2] - T(z_.theta));
    return sqrt_information_.template cast<T>() * e;
  }

  Pose2d z_;
  Eigen::Matrix3d sqrt_information_;  // upper-triangular U, Omega = U^T U
};

struct OdometryCost : RelativePoseError {
  using RelativePoseError::RelativePoseError;
  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = Whitened(a, b);
    return true;
  }
  static ceres::CostFunction* Create(const Pose2d& z, const Eigen::Matrix3d& sqrt_information) {
    return new ceres::AutoDiffCostFunction<OdometryCost, 3, 3, 3>(
        new OdometryCost(z, sqrt_information));
  }
};

// r = s * U e (see RelativePoseError): the switched-off link contributes nothing.
struct SwitchableCost : RelativePoseError {
  using RelativePoseError::RelativePoseError;
  template <typename T>
  bool operator()(const T* a, const T* b, const T* s, T* residual) const {
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = s[0] * Whitened(a, b);
    return true;
  }
  static ceres::CostFunction* Create(const Pose2d& z, const Eigen::Matrix3d& sqrt_information) {
    return new ceres::AutoDiffCostFunction<SwitchableCost, 3, 3, 3, 1>(
        new SwitchableCost(z, sqrt_information));
  }
};

// The switch prior (paper Eq. 5): s ~ N(gamma = 1, Xi), Xi = sigma^2, so its negative
// log-likelihood is (1 - s)^2 / sigma^2 and the whitened residual is (1 - s) / sigma. Without
// it every switch would go to 0 (the trivial minimum that ignores all links). The sigma is read
// through a pointer at every evaluation, so the continuation can widen it between solves of
// one problem.
struct SwitchPriorCost {
  explicit SwitchPriorCost(const double* inv_sigma) : inv_sigma_(inv_sigma) {}
  template <typename T>
  bool operator()(const T* s, T* residual) const {
    residual[0] = (T(1.0) - s[0]) * T(*inv_sigma_);
    return true;
  }
  static ceres::CostFunction* Create(const double* inv_sigma) {
    return new ceres::AutoDiffCostFunction<SwitchPriorCost, 1, 1>(new SwitchPriorCost(inv_sigma));
  }
  const double* inv_sigma_;
};

bool Finite(const Pose2d& p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.theta);
}

[[noreturn]] void ThrowEdge(size_t i, const PoseGraphEdge& e, const std::string& why) {
  std::ostringstream os;
  os << "OptimizePoseGraph: edge " << i << " (" << e.from << " -> " << e.to << "): " << why;
  throw std::invalid_argument(os.str());
}

}  // namespace

double WrapAngle(double angle) { return WrapAngleT(angle); }

bool PoseGraphOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& why) {
    if (error != nullptr) *error = why;
    return false;
  };
  if (!(switch_prior_sigma > 0.0) || !std::isfinite(switch_prior_sigma))
    return fail("switch_prior_sigma must be finite and > 0");
  if (continuation_stages < 1) return fail("continuation_stages must be >= 1");
  if (continuation_stages > 1 &&
      (!(continuation_start_sigma > 0.0) || !(continuation_start_sigma <= switch_prior_sigma)))
    return fail("continuation_start_sigma must be in (0, switch_prior_sigma]");
  if (max_num_iterations < 1) return fail("max_num_iterations must be >= 1");
  if (!(function_tolerance >= 0.0) || !(gradient_tolerance >= 0.0) ||
      !(parameter_tolerance >= 0.0))
    return fail("tolerances must be >= 0");
  if (num_threads < 1) return fail("num_threads must be >= 1");
  return true;
}

PoseGraphResult OptimizePoseGraph(const std::vector<Pose2d>& initial,
                                  const std::vector<PoseGraphEdge>& edges,
                                  const PoseGraphOptions& options,
                                  const std::vector<bool>* constant_nodes) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("OptimizePoseGraph: " + error);
  if (constant_nodes != nullptr && constant_nodes->size() != initial.size()) {
    throw std::invalid_argument("OptimizePoseGraph: " + std::to_string(constant_nodes->size()) +
                                " constant-node flags for " + std::to_string(initial.size()) + " nodes");
  }
  for (size_t i = 0; i < initial.size(); ++i) {
    if (!Finite(initial[i]))
      throw std::invalid_argument("OptimizePoseGraph: initial pose " + std::to_string(i) +
                                  " is not finite");
  }
  const int n = static_cast<int>(initial.size());
  // Validate everything before building anything, so a throw leaves nothing half-made.
  std::vector<Eigen::Matrix3d> sqrt_info(edges.size());
  for (size_t i = 0; i < edges.size(); ++i) {
    const PoseGraphEdge& e = edges[i];
    if (e.from < 0 || e.from >= n || e.to < 0 || e.to >= n)
      ThrowEdge(i, e, "node id out of range [0, " + std::to_string(n) + ")");
    if (e.from == e.to) ThrowEdge(i, e, "from == to");
    if (!Finite(e.from_from_to)) ThrowEdge(i, e, "from_from_to is not finite");
    if (!e.information.allFinite()) ThrowEdge(i, e, "information is not finite");
    const double scale = e.information.cwiseAbs().maxCoeff();
    if (!((e.information - e.information.transpose()).cwiseAbs().maxCoeff() <= 1e-9 * scale))
      ThrowEdge(i, e, "information is not symmetric");
    const Eigen::LLT<Eigen::Matrix3d> llt(e.information);
    sqrt_info[i] = llt.matrixU();
    if (llt.info() != Eigen::Success || !(sqrt_info[i].diagonal().minCoeff() > 0.0))
      ThrowEdge(i, e, "information is not positive definite");
  }

  PoseGraphResult result;
  std::vector<std::array<double, 3>> poses(initial.size());
  for (size_t i = 0; i < initial.size(); ++i)
    poses[i] = {initial[i].x, initial[i].y, WrapAngle(initial[i].theta)};
  std::vector<double> switches;
  for (const PoseGraphEdge& e : edges)
    if (e.switchable) switches.push_back(1.0);  // paper: initial gamma = 1 (link trusted)
  if (initial.empty()) {
    result.usable = true;
    result.message = "empty graph";
    return result;
  }

  ceres::Problem problem;
  double inv_switch_sigma = 1.0 / options.switch_prior_sigma;
  size_t k = 0;
  for (size_t i = 0; i < edges.size(); ++i) {
    const PoseGraphEdge& e = edges[i];
    double* a = poses[e.from].data();
    double* b = poses[e.to].data();
    if (!e.switchable) {
      problem.AddResidualBlock(OdometryCost::Create(e.from_from_to, sqrt_info[i]), nullptr, a, b);
      continue;
    }
    double* s = &switches[k++];
    problem.AddResidualBlock(SwitchableCost::Create(e.from_from_to, sqrt_info[i]), nullptr, a, b,
                             s);
    problem.AddResidualBlock(SwitchPriorCost::Create(&inv_switch_sigma), nullptr, s);
    // Psi(s) = s is only meaningful on [0, 1] (paper Sec. III-C).
    problem.SetParameterLowerBound(s, 0, 0.0);
    problem.SetParameterUpperBound(s, 0, 1.0);
  }
  // Gauge: relative measurements leave a global SE(2) free; pin node 0 at its initial value,
  // or the given constant nodes. A node in no edge is not in the problem and simply keeps its
  // initial pose.
  bool any_constant = false;
  if (constant_nodes != nullptr) {
    for (size_t i = 0; i < poses.size(); ++i) {
      if (!(*constant_nodes)[i]) continue;
      any_constant = true;
      if (problem.HasParameterBlock(poses[i].data())) problem.SetParameterBlockConstant(poses[i].data());
    }
  }
  if (!any_constant && problem.HasParameterBlock(poses[0].data()))
    problem.SetParameterBlockConstant(poses[0].data());

  ceres::Solver::Options solver;
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.linear_solver_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ||
              ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)
          ? ceres::SPARSE_NORMAL_CHOLESKY
          : ceres::DENSE_QR;
  solver.max_num_iterations = options.max_num_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.gradient_tolerance = options.gradient_tolerance;
  solver.parameter_tolerance = options.parameter_tolerance;
  solver.num_threads = options.num_threads;
  solver.minimizer_progress_to_stdout = options.verbose;
  solver.logging_type = options.verbose ? ceres::PER_MINIMIZER_ITERATION : ceres::SILENT;

  ceres::Solver::Summary summary;
  if (problem.NumResidualBlocks() > 0) {
    // Continuation (see PoseGraphOptions): the switch prior's sigma grows geometrically from
    // continuation_start_sigma to switch_prior_sigma, each solve warm-started from the last; a
    // graph without switches needs one solve.
    const int stages = switches.empty() ? 1 : options.continuation_stages;
    result.usable = true;
    for (int stage = 0; stage < stages && result.usable; ++stage) {
      const double sigma =
          stages == 1 ? options.switch_prior_sigma
                      : options.continuation_start_sigma *
                            std::pow(options.switch_prior_sigma / options.continuation_start_sigma,
                                     static_cast<double>(stage) / (stages - 1));
      inv_switch_sigma = 1.0 / sigma;
      ceres::Solve(solver, &problem, &summary);
      result.usable = summary.IsSolutionUsable();
      result.iterations += static_cast<int>(summary.iterations.size());
    }
    result.final_cost = summary.final_cost;
    result.message = summary.BriefReport();
  } else {
    result.usable = true;
    result.message = "no edges";
  }
  result.poses.reserve(poses.size());
  for (const auto& p : poses) result.poses.push_back({p[0], p[1], WrapAngle(p[2])});
  result.switches = std::move(switches);
  return result;
}

}  // namespace emloc::sidechannel
