#include "calib/solvers/camera_calibration_bundle.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <utility>

#include <ceres/manifold.h>
#include <Eigen/Cholesky>

#include "calib/core/manifolds.h"
#include "calib/core/thread_pool.h"

namespace eurocalib::solvers::camera_ba {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;
constexpr int kK = kNumCameraParams;  // intrinsics columns of a camera
constexpr int kChunkFrames = 8;       // frames per job: fixed, so the sums do not depend on threads

class BundleSystem {
 public:
  BundleSystem(CameraModelType model, int num_cameras, const std::vector<Block>& blocks,
               const BundleParameters& parameters, double huber_px);
  BundleSummary Solve(const BundleOptions& options, const RunHooks& hooks, const Progress* stage);
  // The normal equations of the current point (the last assembled: Solve leaves the best point).
  void Export(double cost, NormalEquations* out) const;

  // The system LevenbergMarquardt (levenberg_marquardt.h) steps. A step's candidate is
  // evaluated with its normal equations at once (into trial_): a step is nearly always taken,
  // and its point's equations are then those of the next step, where Ceres evaluates the cost
  // first and the Jacobian again on success. The same numbers.
  double GradientMaxNorm() const {
    return eq_.gy.size() + eq_.gf.size() == 0
               ? 0.0
               : std::max(eq_.gy.lpNorm<Eigen::Infinity>(), eq_.gf.lpNorm<Eigen::Infinity>());
  }
  // Solves (H + mu D) d = -g by eliminating the poses; false when not positive definite.
  bool DampedStep(double mu, Eigen::VectorXd* d) const;
  double ModelDecrease(const Eigen::VectorXd& d, double mu) const {
    Eigen::VectorXd g(d.size());
    g << eq_.gy, eq_.gf;
    return -0.5 * g.dot(d) + 0.5 * mu * eq_.diag.dot(d.cwiseAbs2());
  }
  void Plus(const Eigen::VectorXd& d);
  std::vector<double> Values() const;
  void SetValues(const std::vector<double>& v);
  bool EvaluateCandidate(double* cost) { return Evaluate(&trial_, cost); }
  bool Accept(double*) {
    std::swap(eq_, trial_);
    return true;
  }

 private:
  // A worker's buffers for one block: the residuals and the ambient Jacobians the cost writes,
  // and the tangent Jacobian [K | pose | phi, t] formed from them.
  struct Scratch {
    Eigen::VectorXd r;
    Eigen::Matrix<double, Eigen::Dynamic, kK, Eigen::RowMajor> Jk;
    Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> Jp;
    Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor> Jq;
    Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> Jt;
    Eigen::Matrix<double, Eigen::Dynamic, kK + 12> J;
  };
  struct Chunk {
    bool ok = true;
    double cost = 0.0;
    Eigen::MatrixXd U;   // G x G, this chunk's frames' share
    Eigen::VectorXd gy;  // G
  };
  // Normal equations: U (G x G), g_y; per frame k V_k (columns 6k..), W_k (G x 6, columns
  // 6k..), g_k; the clamped diag(H) (globals, then the frames' poses).
  struct Equations {
    Eigen::MatrixXd U, V, W;
    Eigen::VectorXd gy, gf, diag;
  };
  // Frame k's blocks into its V_k, W_k, g_k in `eq` (nullptr: the cost only) and the chunk's U,
  // g_y; false when a corner cannot be projected.
  bool EvaluateFrame(int k, Equations* eq, Scratch* s, Chunk* chunk);
  // The cost (and, into `eq` unless nullptr, the normal equations); false when not finite.
  bool Evaluate(Equations* eq, double* cost);
  int threads_ = 0;
  int ExtColumn(int c) const { return kK * C_ + 6 * (c - 1); }

  const int C_, G_;
  const BundleParameters& x_;
  std::vector<std::unique_ptr<FrameTargetReprojectionCost>> costs_;  // per block
  std::vector<int> block_camera_;
  std::vector<std::vector<int>> frame_blocks_;  // per problem frame k: its blocks, in input order
  std::vector<int> frames_;                     // problem frame k -> index into x_.poses
  int max_rows_ = 0;
  long long num_residuals_ = 0;
  std::vector<Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> q_plus_;  // d (Exp(phi) q) / d phi at 0
  Equations eq_;                                                      // at the current point
  Equations trial_;                                                   // at a step's candidate point
};

BundleSystem::BundleSystem(CameraModelType model, int num_cameras, const std::vector<Block>& blocks,
                           const BundleParameters& parameters, double huber_px)
    : C_(num_cameras), G_(kK * num_cameras + 6 * (num_cameras - 1)), x_(parameters) {
  std::vector<int> k_of(parameters.poses.size(), -1);
  for (size_t b = 0; b < blocks.size(); ++b) {
    const Block& block = blocks[b];
    if (block.camera < 0 || block.camera >= C_ || block.frame < 0 ||
        block.frame >= static_cast<int>(parameters.poses.size())) {
      throw std::logic_error("SolveBundle: a block's camera or frame is out of range");
    }
    costs_.push_back(
        std::make_unique<FrameTargetReprojectionCost>(model, block.camera > 0, huber_px, block.corners));
    block_camera_.push_back(block.camera);
    int& k = k_of[block.frame];
    if (k < 0) {
      k = static_cast<int>(frames_.size());
      frames_.push_back(block.frame);
      frame_blocks_.emplace_back();
    }
    frame_blocks_[k].push_back(static_cast<int>(b));
    max_rows_ = std::max(max_rows_, 2 * static_cast<int>(block.corners.size()));
    num_residuals_ += 2 * static_cast<long long>(block.corners.size());
  }
  q_plus_.resize(C_);
}

bool BundleSystem::EvaluateFrame(int k, Equations* eq, Scratch* s, Chunk* chunk) {
  const bool assemble = eq != nullptr;
  if (!assemble) {
    for (int b : frame_blocks_[k]) {
      const int c = block_camera_[b];
      const double* params[] = {x_.intrinsics[c], x_.poses[frames_[k]], c > 0 ? x_.rotation[c] : nullptr,
                                c > 0 ? x_.translation[c] : nullptr};
      if (!costs_[b]->Evaluate(params, s->r.data(), nullptr)) return false;
      chunk->cost += 0.5 * s->r.head(costs_[b]->num_residuals()).squaredNorm();
    }
    return true;
  }
  double* pose = x_.poses[frames_[k]];
  auto V = eq->V.middleCols<6>(6 * k);
  auto W = eq->W.middleCols<6>(6 * k);
  auto g_f = eq->gf.segment<6>(6 * k);
  V.setZero();
  W.setZero();
  g_f.setZero();
  for (int b : frame_blocks_[k]) {
    const int c = block_camera_[b];
    const int rows = costs_[b]->num_residuals();
    const double* params[] = {x_.intrinsics[c], pose, c > 0 ? x_.rotation[c] : nullptr,
                              c > 0 ? x_.translation[c] : nullptr};
    double* jac[] = {s->Jk.data(), s->Jp.data(), s->Jq.data(), s->Jt.data()};
    if (!costs_[b]->Evaluate(params, s->r.data(), jac)) return false;
    const auto r = s->r.head(rows);
    chunk->cost += 0.5 * r.squaredNorm();
    // Tangent Jacobian of the block: [K_c | pose | phi_c, t_c] (the last two for c > 0 only).
    const int n = c > 0 ? kK + 12 : kK + 6;
    auto J = s->J.topLeftCorner(rows, n);
    J.leftCols<kK>() = s->Jk.topRows(rows);
    J.middleCols<6>(kK) = s->Jp.topRows(rows);
    if (c > 0) {
      J.middleCols<3>(kK + 6) = s->Jq.topRows(rows) * q_plus_[c];
      J.rightCols<3>() = s->Jt.topRows(rows);
    }
    Eigen::Matrix<double, kK + 12, kK + 12> H;
    H.topLeftCorner(n, n).setZero();
    H.topLeftCorner(n, n).selfadjointView<Eigen::Lower>().rankUpdate(J.transpose());
    H.topLeftCorner(n, n).triangularView<Eigen::StrictlyUpper>() = H.topLeftCorner(n, n).transpose();
    Eigen::Matrix<double, kK + 12, 1> g;
    g.head(n).noalias() = J.transpose() * r;
    const int k0 = kK * c;
    chunk->U.block<kK, kK>(k0, k0) += H.topLeftCorner<kK, kK>();
    chunk->gy.segment<kK>(k0) += g.head<kK>();
    W.middleRows<kK>(k0) += H.block<kK, 6>(0, kK);
    V += H.block<6, 6>(kK, kK);
    g_f += g.segment<6>(kK);
    if (c > 0) {
      const int e0 = ExtColumn(c);
      chunk->U.block<6, 6>(e0, e0) += H.block<6, 6>(kK + 6, kK + 6);
      chunk->U.block<kK, 6>(k0, e0) += H.block<kK, 6>(0, kK + 6);
      chunk->U.block<6, kK>(e0, k0) += H.block<6, kK>(kK + 6, 0);
      chunk->gy.segment<6>(e0) += g.segment<6>(kK + 6);
      W.middleRows<6>(e0) += H.block<6, 6>(kK + 6, kK);
    }
  }
  return true;
}

bool BundleSystem::Evaluate(Equations* eq, double* cost) {
  const int F = static_cast<int>(frames_.size());
  const bool assemble = eq != nullptr;
  if (assemble) {
    const std::unique_ptr<ceres::Manifold> manifold(NewRotationManifold());
    for (int c = 1; c < C_; ++c) manifold->PlusJacobian(x_.rotation[c], q_plus_[c].data());
    eq->U.setZero(G_, G_);
    eq->gy.setZero(G_);
    eq->V.resize(6, 6 * F);
    eq->W.resize(G_, 6 * F);
    eq->gf.resize(6 * F);
  }
  const int num_chunks = (F + kChunkFrames - 1) / kChunkFrames;
  const int threads = ResolveThreads(threads_, num_chunks);
  std::vector<Scratch> scratch(threads);
  for (Scratch& s : scratch) {
    s.r.resize(max_rows_);
    s.Jk.resize(max_rows_, kK);
    s.Jp.resize(max_rows_, 6);
    s.Jq.resize(max_rows_, 4);
    s.Jt.resize(max_rows_, 3);
    s.J.resize(max_rows_, kK + 12);
  }
  *cost = 0.0;
  bool ok = true;
  // A chunk's result is a few kB: a window of every chunk lets the workers run ahead of one that
  // was descheduled on a busy machine.
  RunOrdered<Chunk>(
      num_chunks, threads, num_chunks,
      [&](int i, int worker) {
        Chunk chunk;
        if (assemble) {
          chunk.U.setZero(G_, G_);
          chunk.gy.setZero(G_);
        }
        const int end = std::min(F, (i + 1) * kChunkFrames);
        for (int k = i * kChunkFrames; k < end && chunk.ok; ++k) {
          chunk.ok = EvaluateFrame(k, eq, &scratch[worker], &chunk);
        }
        return chunk;
      },
      [&](int, Chunk&& chunk) {
        if (!chunk.ok) return ok = false;
        *cost += chunk.cost;
        if (assemble) {
          eq->U += chunk.U;
          eq->gy += chunk.gy;
        }
        return true;
      },
      Caller::kWorks);
  if (!ok) return false;
  if (assemble) {
    eq->diag.resize(G_ + 6 * F);
    eq->diag.head(G_) = eq->U.diagonal();
    for (int k = 0; k < F; ++k) eq->diag.segment<6>(G_ + 6 * k) = eq->V.middleCols<6>(6 * k).diagonal();
    eq->diag = eq->diag.cwiseMax(1e-6).cwiseMin(1e32);
  }
  return std::isfinite(*cost);
}

bool BundleSystem::DampedStep(double mu, Eigen::VectorXd* d) const {
  const int F = static_cast<int>(frames_.size());
  const Equations& e = eq_;
  Eigen::MatrixXd S = e.U;
  S.diagonal() += mu * e.diag.head(G_);
  Eigen::VectorXd rhs = -e.gy;
  std::vector<Matrix6d> V_inv(F);
  Eigen::MatrixXd Y(G_, 6 * F);  // W_k (V_k + mu D_k)^-1
  for (int k = 0; k < F; ++k) {
    Matrix6d Vd = e.V.middleCols<6>(6 * k);
    Vd.diagonal() += mu * e.diag.segment<6>(G_ + 6 * k);
    const Eigen::LLT<Matrix6d> llt(Vd);
    if (llt.info() != Eigen::Success) return false;
    V_inv[k] = llt.solve(Matrix6d::Identity());
    auto Y_k = Y.middleCols<6>(6 * k);
    Y_k.noalias() = e.W.middleCols<6>(6 * k) * V_inv[k];
    S.noalias() -= Y_k * e.W.middleCols<6>(6 * k).transpose();
    rhs.noalias() += Y_k * e.gf.segment<6>(6 * k);
  }
  const Eigen::LLT<Eigen::MatrixXd> llt(S);
  if (llt.info() != Eigen::Success) return false;
  d->resize(G_ + 6 * F);
  d->head(G_) = llt.solve(rhs);
  for (int k = 0; k < F; ++k) {
    d->segment<6>(G_ + 6 * k) =
        -(V_inv[k] * e.gf.segment<6>(6 * k) + Y.middleCols<6>(6 * k).transpose() * d->head(G_));
  }
  return true;
}

void BundleSystem::Plus(const Eigen::VectorXd& d) {
  for (int c = 0; c < C_; ++c) {
    for (int j = 0; j < kK; ++j) x_.intrinsics[c][j] += d[kK * c + j];
    if (c == 0) continue;
    const int e0 = ExtColumn(c);
    double q[4];
    LeftQuaternionPlus().Plus(x_.rotation[c], d.data() + e0, q);
    std::copy(q, q + 4, x_.rotation[c]);
    for (int j = 0; j < 3; ++j) x_.translation[c][j] += d[e0 + 3 + j];
  }
  for (size_t k = 0; k < frames_.size(); ++k) {
    for (int j = 0; j < 6; ++j) x_.poses[frames_[k]][j] += d[G_ + 6 * k + j];
  }
}

std::vector<double> BundleSystem::Values() const {
  std::vector<double> v;
  for (int c = 0; c < C_; ++c) {
    v.insert(v.end(), x_.intrinsics[c], x_.intrinsics[c] + kK);
    if (c == 0) continue;
    v.insert(v.end(), x_.rotation[c], x_.rotation[c] + 4);
    v.insert(v.end(), x_.translation[c], x_.translation[c] + 3);
  }
  for (int f : frames_) v.insert(v.end(), x_.poses[f], x_.poses[f] + 6);
  return v;
}

void BundleSystem::SetValues(const std::vector<double>& v) {
  auto it = v.begin();
  auto take = [&it](double* x, int n) {
    std::copy(it, it + n, x);
    it += n;
  };
  for (int c = 0; c < C_; ++c) {
    take(x_.intrinsics[c], kK);
    if (c == 0) continue;
    take(x_.rotation[c], 4);
    take(x_.translation[c], 3);
  }
  for (int f : frames_) take(x_.poses[f], 6);
}

void BundleSystem::Export(double cost, NormalEquations* out) const {
  out->U = eq_.U;
  out->frames = frames_;
  out->V = eq_.V;
  out->W = eq_.W;
  out->cost = cost;
  out->num_residuals = num_residuals_;
}

BundleSummary BundleSystem::Solve(const BundleOptions& opt, const RunHooks& hooks, const Progress* stage) {
  hooks.CheckInterrupt();
  threads_ = opt.num_threads;
  BundleSummary s;
  auto report = [&](int iteration, double cost) {
    hooks.CheckInterrupt();
    hooks.ReportIteration(stage, iteration, opt.lm.max_iterations, cost);
  };
  s.iterations = 1;
  double cost = 0.0;
  if (!Evaluate(&eq_, &cost)) {
    s.failed = true;
    s.message = "the cost is not finite at the start";
    return s;
  }
  s.initial_cost = s.final_cost = cost;
  report(0, cost);
  const LevenbergMarquardtOutcome lm = LevenbergMarquardt(*this, cost, opt.lm, report);
  s.iterations = lm.iterations + 1;
  s.final_cost = lm.final_cost;
  s.message = lm.message;
  return s;
}

}  // namespace

BundleSummary SolveBundle(CameraModelType model, int num_cameras, const std::vector<Block>& blocks,
                          const BundleParameters& parameters, const BundleOptions& options,
                          const RunHooks& hooks, const Progress* stage, NormalEquations* at_solution) {
  if (num_cameras < 1 || static_cast<int>(parameters.intrinsics.size()) != num_cameras ||
      static_cast<int>(parameters.rotation.size()) != num_cameras ||
      static_cast<int>(parameters.translation.size()) != num_cameras) {
    throw std::logic_error("SolveBundle: one intrinsics, rotation and translation entry per camera expected");
  }
  BundleSystem system(model, num_cameras, blocks, parameters, options.huber_px);
  const BundleSummary summary = system.Solve(options, hooks, stage);
  if (at_solution != nullptr && !summary.failed) system.Export(summary.final_cost, at_solution);
  return summary;
}

}  // namespace eurocalib::solvers::camera_ba
