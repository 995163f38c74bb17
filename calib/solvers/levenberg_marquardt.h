// Levenberg-Marquardt as Ceres runs it, for the solvers that keep their own normal equations
// instead of a Jacobian (groundtruth_chain.h, camera_calibration_bundle.h), so that their minima
// are Ceres' own: a trust region of radius 1/mu and the damped step (H + mu D) d = -g, D = diag(H)
// clamped to [1e-6, 1e32]; the step accepted when the cost falls by more than 1e-3 of the model's
// decrease -g.d - d^T H d / 2 = (-g.d + mu d^T D d) / 2, the radius then grown by
// 1 / max(1/3, 1 - (2 rho - 1)^3) (rho: actual over predicted decrease), else shrunk by a factor
// that doubles with each failure in a row; stopped by Ceres' gradient (|g|_inf), parameter
// (|d| <= tol (|x| + tol)) and function (|cost change| <= tol cost) tolerances, at the last
// accepted point.
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace eurocalib::solvers {

struct LevenbergMarquardtOptions {
  int max_iterations = 30;
  double function_tolerance = 1e-6;
  double gradient_tolerance = 1e-14;
  double parameter_tolerance = 1e-12;
  double initial_trust_region_radius = 1e4;
};

struct LevenbergMarquardtOutcome {
  int iterations = 0;  // steps tried; the start (Ceres' iteration 0) not counted
  double final_cost = 0.0;
  bool converged = false;  // a tolerance was reached (else: the iteration limit)
  std::string message;
};

// From the current point of `system`, whose normal equations and cost `cost` are evaluated.
// System provides:
//   double GradientMaxNorm() const;                        |g|_inf (0 without columns)
//   bool DampedStep(double mu, Eigen::VectorXd* d);        false: H + mu D not positive definite
//   double ModelDecrease(const Eigen::VectorXd& d, double mu) const;
//   std::vector<double> Values() const;  void SetValues(const std::vector<double>&);
//   void Plus(const Eigen::VectorXd& d);
//   bool EvaluateCandidate(double* cost);   the cost at the point Plus left (false: not finite)
//   bool Accept(double* cost);              that point becomes the current one with its normal
//                                           equations (false: they are not finite; the previous
//                                           values are then set back and Accept called again)
// report(iteration, cost) after every iteration (it may throw to stop the run).
template <class System, class Report>
LevenbergMarquardtOutcome LevenbergMarquardt(System& system, double cost,
                                             const LevenbergMarquardtOptions& opt, const Report& report) {
  LevenbergMarquardtOutcome s;
  double radius = opt.initial_trust_region_radius, decrease = 2.0;
  s.message = "iteration limit reached";
  for (int it = 1; it <= opt.max_iterations; ++it) {
    s.iterations = it;
    if (system.GradientMaxNorm() <= opt.gradient_tolerance) {
      s.converged = true;
      s.message = "gradient tolerance reached";
      break;
    }
    const double mu = 1.0 / radius;
    bool accepted = false;
    Eigen::VectorXd d;
    if (system.DampedStep(mu, &d)) {
      const std::vector<double> x = system.Values();
      double x_norm = 0.0;
      for (const double v : x) x_norm += v * v;
      x_norm = std::sqrt(x_norm);
      double new_cost = 0.0;
      bool finite = d.allFinite();
      if (finite) {
        system.Plus(d);
        finite = system.EvaluateCandidate(&new_cost);
      }
      if (finite && d.norm() <= opt.parameter_tolerance * (x_norm + opt.parameter_tolerance)) {
        system.SetValues(x);
        s.converged = true;
        s.message = "parameter tolerance reached";
        break;
      }
      if (finite && std::abs(cost - new_cost) <= opt.function_tolerance * cost) {
        system.SetValues(x);  // as Ceres: the last accepted point
        s.converged = true;
        s.message = "function tolerance reached";
        break;
      }
      const double model = system.ModelDecrease(d, mu);
      const double rho = (cost - new_cost) / model;
      if (finite && model > 0 && rho > 1e-3) {
        if (system.Accept(&new_cost)) {
          cost = new_cost;
          accepted = true;
          radius = std::min(1e16, radius / std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3)));
          decrease = 2.0;
        } else {
          system.SetValues(x);
          system.Accept(&cost);
        }
      } else {
        system.SetValues(x);
      }
    }
    if (!accepted) {
      radius /= decrease;
      decrease *= 2.0;
      if (radius < 1e-32) {
        s.converged = true;
        s.message = "minimum trust region radius reached";
        break;
      }
    }
    s.final_cost = cost;
    report(it, cost);
  }
  s.final_cost = cost;
  return s;
}

}  // namespace eurocalib::solvers
