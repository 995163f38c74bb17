// Ground-truth alignment: the normal equations of a chain of states with a few global blocks,
// solved and marginalised in O(number of states) (internal to groundtruth_alignment.cc).
//
// The problem's free parameter blocks are states x_0 .. x_{N-1} (each the same blocks, b = 15
// tangent columns: R_RB and [p, v, b_g, b_a]) and global blocks y (T_BS, gravity, the clock offset, ...,
// ng columns). Every residual touches at most two consecutive states (an IMU step: k, k+1; a
// tracker sample: k) and any globals, so with J the tangent Jacobian (loss functions applied as
// Ceres does, Triggs' correction)
//   H = J^T J = [T  C; C^T G],  T block tridiagonal (diagonal D_k, off-diagonal B_k = H_{k,k+1}),
// C the state-global coupling (C_k, b x ng), G = H_yy. A general sparse Cholesky of H (Ceres'
// SPARSE_NORMAL_CHOLESKY) keeps the Jacobian, J^T J and its factor of some 10^5 columns, about
// 0.8 GB and 1.7 s per iteration for a 2-minute flight; here the block Cholesky of T is a
// recursion over the states,
//   L_k L_k^T = D_k - U_{k-1}^T U_{k-1},  U_k = L_k^-1 B_k,  V_k = L_k^-1 (C_k - U_{k-1}^T V_{k-1}),
// and the globals' Schur complement is S = G - sum_k V_k^T V_k (the information of y with the
// states eliminated, MarginalInformation's S). A step (H + mu diag(H)) d = -g is the forward
// recursion z_k = L_k^-1 (-g_k - U_{k-1}^T z_{k-1}), S d_y = -g_y - sum V_k^T z_k, and the
// backward one d_k = L_k^-T (z_k - V_k d_y - U_k d_{k+1}). The same recursion backwards gives
// A = T^-1 C (A_k = L_k^-T (V_k - U_k A_{k+1})), the nuisance fit of the efficient score
// (marginal.h). Memory: a few b x b and b x ng blocks per state; time: O(N (b^3 + b^2 ng)).
// The recursions run from both ends of the chain towards its middle state at once (Factor: a
// twisted factorisation), on two cores; the middle state's block takes both sides' corrections.
//
// The minimiser is Levenberg-Marquardt as Ceres runs it (levenberg_marquardt.h).
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

#include <ceres/problem.h>
#include <Eigen/Core>

#include "calib/solvers/common.h"
#include "calib/solvers/levenberg_marquardt.h"
#include "calib/solvers/marginal.h"

namespace eurocalib::solvers::groundtruth {

using ChainSolveOptions = LevenbergMarquardtOptions;

// A ChainSystem's normal equations and factors, kept between the systems of one run.
struct ChainStorage {
  Eigen::MatrixXd D, B, C, Linv, U, V;
};

struct ChainSummary {
  int iterations = 0;  // as Ceres counts them: iteration 0 is the initial point (not counted here)
  double initial_cost = 0.0, final_cost = 0.0;
  bool converged = false;  // a tolerance was reached (else: iteration limit or failure)
  bool failed = false;     // the cost could not be evaluated or no step could be taken
  std::string message;
};

class ChainSystem {
 public:
  // Tangent columns of a state: R_RB (3) and [p, v, b_g, b_a] (12).
  static constexpr int kStateDim = 15;

  // states[k]: the blocks of state k (the same tangent sizes for every state); globals: the
  // other free blocks, in column order. Every other block of the problem must be constant.
  // Throws std::logic_error when a residual does not fit the chain (states further apart).
  // storage: the large matrices, handed from one ChainSystem to the next of the same chain (a
  // fresh system's first touches of its ~10^8 bytes are a tenth of a solve), or nullptr.
  ChainSystem(ceres::Problem* problem, std::vector<std::vector<double*>> states, std::vector<double*> globals,
              ChainStorage* storage = nullptr);
  ~ChainSystem();
  ChainSystem(const ChainSystem&) = delete;
  ChainSystem& operator=(const ChainSystem&) = delete;

  // Levenberg-Marquardt from the blocks' current values (left at the best point). Reports every
  // iteration (0: the start) as progress of `stage` and polls the interrupt (throws Interrupted).
  ChainSummary Solve(const ChainSolveOptions& options, const RunHooks& hooks, const Progress* stage);

  // The information of `interest` (a subset of the globals) with the states and the other
  // globals eliminated, as solvers::Marginalise (unit row weights) computes it.
  MarginalInformation Marginal(const std::vector<double*>& interest, const ScoreTimes* times);

  // The system LevenbergMarquardt (levenberg_marquardt.h) steps; the candidate's cost is
  // evaluated alone, its normal equations only once the step is taken.
  double GradientMaxNorm() const;
  bool DampedStep(double mu, Eigen::VectorXd* d);
  double ModelDecrease(const Eigen::VectorXd& d, double mu) const;
  std::vector<double> Values() const;
  void SetValues(const std::vector<double>& v);
  void Plus(const Eigen::VectorXd& d);
  bool EvaluateCandidate(double* cost) { return Evaluate(false, cost); }
  bool Accept(double* cost) { return Evaluate(true, cost); }

 private:
  struct BlockUse {
    double* x;
    int ambient, tangent;
    int state;   // -1: global
    int column;  // within the state, or the global column
    const ceres::Manifold* manifold;
    int plus;  // its PlusJacobian (ambient x tangent, row-major) in plus_; -1: no manifold
  };
  struct Residual {
    ceres::ResidualBlockId id;
    const ceres::CostFunction* cost;
    const ceres::LossFunction* loss;
    std::vector<double*> params;  // every block, constant ones too
    std::vector<int> use;         // per param: index into uses_, -1 when constant
    int rows;
    int first_state;  // lowest state touched (-1: none)
    bool two_states;  // also first_state + 1
    // EvaluateOne's Jacobian has the columns of states first_state, first_state + 1, then only
    // the globals this residual touches (an IMU step: gravity of some ten): per param its first
    // column (-1: constant), and per global block touched {global column, its column there, width}.
    std::vector<int> column;
    std::vector<std::array<int, 3>> globals;
    int num_global_columns = 0;
  };
  // A worker's buffers for one residual's ambient Jacobians, and its corrected residual and
  // tangent Jacobian by row count.
  struct Scratch {
    std::vector<double> values;
    std::vector<double*> pointers;
    std::map<int, Eigen::VectorXd> r;
    std::map<int, Eigen::MatrixXd> J;
  };
  // A run of kChunk residuals of eval_order_ [begin, end) touching states first .. last (none:
  // last < first); it owns states [lo_end, hi_begin) alone, the others it shares with the
  // chunks beside it.
  static constexpr int kChunk = 1024;
  struct ChunkRange {
    int begin, end, first, last, lo_end, hi_begin;
  };
  // A chunk's blocks of its shared states (in their order) and of the globals (g: those
  // states' gradient, then the globals').
  struct Partial {
    Partial() = default;
    Partial(const ChunkRange& c, int ng);
    int num_local = 0;
    Eigen::MatrixXd D, B, C, G;
    Eigen::VectorXd g;
  };
  // Where a residual's products for state k go (column-major blocks): D_k, B_k, C_k, g_k.
  struct StateBlocks {
    double *D, *B, *C, *g;
  };
  // One residual: corrected residual r (rows) and tangent Jacobian over its own columns
  // (states first_state, first_state + 1, then the globals it touches: Residual::column), false
  // when it cannot be evaluated.
  bool EvaluateOne(const Residual& res, bool jacobian, Scratch* scratch, double* cost, Eigen::VectorXd* r,
                   Eigen::MatrixXd* J) const;
  // The cost (and, with `assemble`, D, B, C, G and the gradient); false when not finite.
  bool Evaluate(bool assemble, double* cost);
  void SwapStorage();
  void ChooseChunks();
  void ClearState(int k);
  void PlusJacobians(int begin, int end);
  StateBlocks BlocksOf(const ChunkRange& c, Partial* p, int k);
  template <int M>
  void Accumulate(const Residual& res, const Eigen::MatrixXd& J, const Eigen::VectorXd& r,
                  const ChunkRange& chunk, Partial* eq);
  // States first, first + dir, ... (count of them): one side of the twisted factorisation
  // (Factor); Edge(k) indexes the off-diagonal block between k and k + dir.
  struct SideRange {
    int first, count, dir;
    int Edge(int k) const { return dir > 0 ? k : k - 1; }
  };
  SideRange Side(int side) const;
  template <typename F>
  void BothSides(const F& f) const;  // f(0) and f(1), on two threads when there are two cores
  using Block = Eigen::Matrix<double, kStateDim, kStateDim>;
  using StateRows = Eigen::Matrix<double, kStateDim, Eigen::Dynamic, Eigen::RowMajor>;
  void FormState(int k, double mu, Block* Dk, StateRows* X) const;
  void Correct(int p, const Block& u, Block* Dk, StateRows* X) const;
  bool EliminateState(int k, Block* Dk, StateRows* X);
  // One side's block Cholesky towards the middle, with the step's forward substitution z_k;
  // s_sum, ry_sum: its sums of V_k^T V_k and V_k^T z_k.
  bool EliminateSide(int side, double mu, Eigen::MatrixXd* s_sum, Eigen::VectorXd* ry_sum);
  // The block Cholesky of H + mu diag(H) (clamped); false when not positive definite.
  bool Factor(double mu, bool with_globals);
  template <typename In, typename Out>
  void BackSubstitute(const In& y, const Out& x) const;
  Eigen::VectorXd Step() const;  // solves (H + mu diag) d = -g with the last factors

  ceres::Problem* problem_;
  ChainStorage* storage_;
  std::vector<BlockUse> uses_;  // every free block: states first (state-major), then globals
  // uses_ of state k: [state_uses_[k], state_uses_[k + 1]); the globals' from state_uses_[n].
  std::vector<int> state_uses_;
  std::vector<Residual> residuals_;
  std::vector<int> eval_order_;  // residuals_ by first state: chunks touch short runs of states
  std::vector<ChunkRange> chunks_;
  std::vector<int> common_states_;  // states no chunk owns alone (shared, or touched by none)
  std::vector<double> plus_;        // PlusJacobians at the values of the last assembling Evaluate
  size_t max_jacobian_size_ = 0;    // of one residual, ambient: a Scratch's size
  int n_ = 0, ng_ = 0;
  int num_rows_ = 0;
  // Normal equations (stored state after state: D_k at columns k b, its lower triangle only, B_k
  // likewise, C_k b x ng).
  Eigen::MatrixXd D_, B_, C_, G_;
  Eigen::VectorXd g_;  // gradient J^T r, states then globals
  Eigen::VectorXd diag_;
  // Factors of the last Factor() call (L_k^-1, lower triangular, in Linv_), and the step's
  // forward substitution z = L^-1 (-g) (states) and -g_y - sum_k V_k^T z_k (ry_).
  Eigen::MatrixXd Linv_, U_, V_, S_;
  Eigen::VectorXd z_, ry_;
};

}  // namespace eurocalib::solvers::groundtruth
