#pragma once

// A robust 2D pose-graph optimiser with switchable constraints (Suenderhauf & Protzel,
// "Switchable Constraints for Robust Pose Graph SLAM", IROS 2012). Nodes are planar poses in
// one common world frame (floor metres, radians, counter-clockwise). Odometry edges are always
// on; each switchable (loop / co-location) edge gets a switch variable s in [0, 1], starting at
// 1, that scales its whitened residual, plus a prior residual (1 - s) / switch_prior_sigma that
// keeps it on unless the data disagree. A wrong link can thus be switched off by the optimiser
// instead of bending the whole trajectory. The gauge is fixed by holding the first node at its
// initial value. Built on Ceres (kept private: no Ceres type appears here).

#include <string>
#include <vector>

#include <Eigen/Core>

namespace emloc::sidechannel {

struct Pose2d {
  double x = 0.0;      // metres
  double y = 0.0;      // metres
  double theta = 0.0;  // radians, wrapped to [-pi, pi) on output
};

struct PoseGraphEdge {
  int from = 0;  // index into the node vector
  int to = 0;    // index into the node vector
  // The 'to' pose expressed in the 'from' frame: translation R(theta_from)^T (p_to - p_from),
  // rotation theta_to - theta_from.
  Pose2d from_from_to;
  // Inverse covariance of from_from_to in (x, y, theta) order; symmetric positive definite.
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();
  // true for loop / co-location links that may be wrong (get a switch); false for odometry.
  bool switchable = false;
};

struct PoseGraphOptions {
  // Xi = sigma^2 of the switch prior (paper Eq. 5); 1 as in the paper. Smaller holds switches on
  // harder, larger lets them go off more easily.
  double switch_prior_sigma = 1.0;
  // Continuation against a poor initial guess. Minimising over s, a switchable link costs
  // r^2 / (1 + Xi r^2) (r its whitened residual): a Geman-McClure kernel of scale 1 / sigma, so
  // with sigma = 1 a correct link whose residual is still large because the initial poses have
  // drifted (say 5 sigma of the link) looks like an outlier, is switched off at once and never
  // pulls the poses into place. So the graph is solved continuation_stages times, the prior's
  // sigma growing geometrically from continuation_start_sigma (the kernel wide, nearly least
  // squares) to switch_prior_sigma, each solve warm-started from the previous one: graduated
  // non-convexity (Yang et al., RA-L 2020) applied to the switches. 1 stage = the paper's single
  // solve at switch_prior_sigma.
  int continuation_stages = 6;
  double continuation_start_sigma = 0.05;
  int max_num_iterations = 200;     // Levenberg-Marquardt iterations
  double function_tolerance = 1e-10;  // Ceres relative cost-change stop
  double gradient_tolerance = 1e-12;
  double parameter_tolerance = 1e-10;
  int num_threads = 1;              // Ceres Jacobian / linear-solver threads
  bool verbose = false;             // print Ceres' per-iteration progress to stdout
  bool Check(std::string* error) const;
};

struct PoseGraphResult {
  bool usable = false;          // Ceres summary.IsSolutionUsable()
  std::vector<Pose2d> poses;    // optimised, one per input node, same world frame as input
  std::vector<double> switches; // one per switchable edge, in input order, in [0, 1]
  int iterations = 0;           // Ceres iterations (successful + unsuccessful), all stages
  double final_cost = 0.0;      // Ceres final cost (0.5 * sum of squared residuals)
  std::string message;          // Ceres' termination message / brief report
};

// Throws std::invalid_argument (naming the offending edge or node) for bad options, node ids out
// of range or from == to, non-finite poses or information, or non-SPD information.
// `constant_nodes` (one flag per node, or null): nodes held at their initial pose (e.g. surveyed
// ones); when any is, they fix the gauge and node 0 is free unless flagged. Throws for a size
// mismatch.
PoseGraphResult OptimizePoseGraph(const std::vector<Pose2d>& initial,
                                  const std::vector<PoseGraphEdge>& edges,
                                  const PoseGraphOptions& options,
                                  const std::vector<bool>* constant_nodes = nullptr);

// Wraps an angle to [-pi, pi).
double WrapAngle(double angle);

}  // namespace emloc::sidechannel
