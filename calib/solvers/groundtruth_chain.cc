#include "calib/solvers/groundtruth_chain.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <type_traits>
#include <unordered_map>

#include <ceres/cost_function.h>
#include <ceres/loss_function.h>
#include <ceres/manifold.h>
#include <Eigen/Cholesky>

#include "calib/core/thread_pool.h"

namespace eurocalib::solvers::groundtruth {

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

ChainSystem::ChainSystem(ceres::Problem* problem, std::vector<std::vector<double*>> states,
                         std::vector<double*> globals, ChainStorage* storage)
    : problem_(problem), storage_(storage), n_(static_cast<int>(states.size())) {
  SwapStorage();
  std::unordered_map<const double*, int> index;
  auto add = [&](double* x, int state, int column) {
    const int tangent = problem->ParameterBlockTangentSize(x);
    index[x] = static_cast<int>(uses_.size());
    const ceres::Manifold* manifold = problem->GetManifold(x);
    const int ambient = problem->ParameterBlockSize(x);
    uses_.push_back(
        {x, ambient, tangent, state, column, manifold, manifold ? static_cast<int>(plus_.size()) : -1});
    if (manifold) plus_.resize(plus_.size() + static_cast<size_t>(ambient) * tangent);
    return tangent;
  };
  for (int k = 0; k < n_; ++k) {
    state_uses_.push_back(static_cast<int>(uses_.size()));
    int column = 0;
    for (double* x : states[k]) column += add(x, k, column);
    if (column != kStateDim) throw std::logic_error("ChainSystem: a state is not 15 tangent columns");
  }
  state_uses_.push_back(static_cast<int>(uses_.size()));
  for (double* x : globals) ng_ += add(x, -1, ng_);
  // Whether each block is constant and its size, once per block (not per residual that uses it).
  std::vector<bool> constant(uses_.size());
  for (size_t i = 0; i < uses_.size(); ++i) constant[i] = problem->IsParameterBlockConstant(uses_[i].x);
  std::unordered_map<const double*, int> others;  // the constant blocks: their ambient sizes
  std::vector<ceres::ResidualBlockId> ids;
  problem->GetResidualBlocks(&ids);
  residuals_.reserve(ids.size());
  for (const ceres::ResidualBlockId id : ids) {
    Residual r{id,
               problem->GetCostFunctionForResidualBlock(id),
               problem->GetLossFunctionForResidualBlock(id),
               {},
               {},
               0,
               -1,
               false};
    problem->GetParameterBlocksForResidualBlock(id, &r.params);
    r.rows = r.cost->num_residuals();
    size_t jacobian_size = 0;
    int hi = -1;
    for (double* x : r.params) {
      const auto it = index.find(x);
      if (it == index.end() || constant[it->second]) {
        auto [o, added] = others.try_emplace(x, 0);
        if (added) {
          if (!problem->IsParameterBlockConstant(x))
            throw std::logic_error("ChainSystem: a free block is neither a state nor a global");
          o->second = problem->ParameterBlockSize(x);
        }
        jacobian_size += static_cast<size_t>(r.rows) * o->second;
        r.use.push_back(-1);
        continue;
      }
      jacobian_size += static_cast<size_t>(r.rows) * uses_[it->second].ambient;
      r.use.push_back(it->second);
      const int s = uses_[it->second].state;
      if (s < 0) continue;
      r.first_state = r.first_state < 0 ? s : std::min(r.first_state, s);
      hi = std::max(hi, s);
    }
    if (hi - r.first_state > 1)
      throw std::logic_error("ChainSystem: a residual spans non-consecutive states");
    r.two_states = r.first_state >= 0 && hi > r.first_state;
    max_jacobian_size_ = std::max(max_jacobian_size_, jacobian_size);
    for (const int use : r.use) {
      if (use < 0) {
        r.column.push_back(-1);
        continue;
      }
      const BlockUse& u = uses_[use];
      if (u.state >= 0) {
        r.column.push_back((u.state - r.first_state) * kStateDim + u.column);
      } else {
        r.column.push_back(2 * kStateDim + r.num_global_columns);
        r.globals.push_back({u.column, r.num_global_columns, u.tangent});
        r.num_global_columns += u.tangent;
      }
    }
    num_rows_ += r.rows;
    residuals_.push_back(std::move(r));
  }
  // Residuals touching no state last; the rest by their first state (stable: the problem's
  // order among equals).
  eval_order_.resize(residuals_.size());
  for (size_t i = 0; i < eval_order_.size(); ++i) eval_order_[i] = static_cast<int>(i);
  auto key = [&](int i) {
    const int s = residuals_[i].first_state;
    return s < 0 ? n_ : s;
  };
  std::stable_sort(eval_order_.begin(), eval_order_.end(), [&](int a, int c) { return key(a) < key(c); });
  ChooseChunks();
}

// Chunks of kChunk residuals in eval_order_, and which of their states other chunks touch too:
// sorted by first state, a chunk shares at most the two states at each end of its run with its
// neighbours, so the states it owns alone are one contiguous range.
void ChainSystem::ChooseChunks() {
  const int n_res = static_cast<int>(eval_order_.size());
  std::vector<int> touches(n_ + 1, 0);  // chunks per state, as a difference array
  for (int begin = 0; begin < n_res; begin += kChunk) {
    ChunkRange c{begin, std::min(n_res, begin + kChunk), n_, -1, 0, 0};
    for (int j = c.begin; j < c.end; ++j) {
      const Residual& res = residuals_[eval_order_[j]];
      if (res.first_state < 0) continue;
      c.first = std::min(c.first, res.first_state);
      c.last = std::max(c.last, res.first_state + (res.two_states ? 1 : 0));
    }
    if (c.last < 0) c.first = 0;  // touches no state: an empty run
    ++touches[c.first];
    --touches[c.last + 1];
    chunks_.push_back(c);
  }
  for (int k = 1; k <= n_; ++k) touches[k] += touches[k - 1];
  for (ChunkRange& c : chunks_) {
    c.lo_end = c.first;
    while (c.lo_end <= c.last && touches[c.lo_end] > 1) ++c.lo_end;
    c.hi_begin = c.last + 1;
    while (c.hi_begin > c.lo_end && touches[c.hi_begin - 1] > 1) --c.hi_begin;
    for (int k = c.lo_end; k < c.hi_begin; ++k) {
      if (touches[k] != 1) throw std::logic_error("ChainSystem: a chunk shares a state inside its run");
    }
  }
  for (int k = 0; k < n_; ++k) {
    if (touches[k] != 1) common_states_.push_back(k);
  }
}

ChainSystem::~ChainSystem() { SwapStorage(); }

void ChainSystem::SwapStorage() {
  if (storage_ == nullptr) return;
  D_.swap(storage_->D);
  B_.swap(storage_->B);
  C_.swap(storage_->C);
  Linv_.swap(storage_->Linv);
  U_.swap(storage_->U);
  V_.swap(storage_->V);
}

bool ChainSystem::EvaluateOne(const Residual& res, bool jacobian, Scratch* scratch, double* cost,
                              Eigen::VectorXd* r, Eigen::MatrixXd* J) const {
  const int m = res.rows;
  const size_t np = res.params.size();
  r->resize(m);
  std::vector<double*>& jp = scratch->pointers;
  jp.assign(np, nullptr);
  scratch->values.resize(max_jacobian_size_);
  size_t offset = 0;
  for (size_t p = 0; jacobian && p < np; ++p) {
    if (res.use[p] < 0) continue;
    jp[p] = scratch->values.data() + offset;
    offset += static_cast<size_t>(m) * uses_[res.use[p]].ambient;
  }
  if (!res.cost->Evaluate(res.params.data(), r->data(), jacobian ? jp.data() : nullptr)) return false;
  if (!r->allFinite()) return false;
  const double sq = r->squaredNorm();
  double rho[3] = {sq, 1.0, 0.0};
  if (res.loss != nullptr) res.loss->Evaluate(sq, rho);
  *cost = 0.5 * rho[0];
  if (!std::isfinite(*cost)) return false;
  if (jacobian) {
    J->setZero(m, 2 * kStateDim + res.num_global_columns);
    for (size_t p = 0; p < np; ++p) {
      if (res.use[p] < 0) continue;
      const BlockUse& u = uses_[res.use[p]];
      auto cols = J->middleCols(res.column[p], u.tangent);
      const Eigen::Map<const RowMajorMatrix> ja(jp[p], m, u.ambient);
      if (u.manifold != nullptr) {
        cols.noalias() =
            ja.lazyProduct(Eigen::Map<const RowMajorMatrix>(plus_.data() + u.plus, u.ambient, u.tangent));
      } else {
        cols = ja;
      }
    }
    if (!J->allFinite()) return false;
  }
  if (res.loss != nullptr) {
    // Ceres' Corrector (Triggs): r <- s r and J <- sqrt(rho') (I - alpha r r^T / |r|^2) J, so
    // that the Gauss-Newton model of rho(|r|^2)/2 is that of the corrected linear residual.
    const double sqrt_rho1 = std::sqrt(rho[1]);
    double scaling = sqrt_rho1, alpha_sq_norm = 0.0;
    if (sq > 0.0 && rho[2] > 0.0) {
      const double alpha = 1.0 - std::sqrt(1.0 + 2.0 * sq * rho[2] / rho[1]);
      scaling = sqrt_rho1 / (1.0 - alpha);
      alpha_sq_norm = alpha / sq;
    }
    if (jacobian) {
      if (alpha_sq_norm != 0.0) *J -= alpha_sq_norm * (*r) * (r->transpose() * (*J));
      *J *= sqrt_rho1;
    }
    *r *= scaling;
  }
  return true;
}

ChainSystem::Partial::Partial(const ChunkRange& c, int ng)
    : num_local((c.lo_end - c.first) + (c.last + 1 - c.hi_begin)),
      D(Eigen::MatrixXd::Zero(kStateDim, kStateDim * num_local)),
      B(Eigen::MatrixXd::Zero(kStateDim, kStateDim * num_local)),
      C(Eigen::MatrixXd::Zero(kStateDim, ng * num_local)),
      G(Eigen::MatrixXd::Zero(ng, ng)),
      g(Eigen::VectorXd::Zero(kStateDim * num_local + ng)) {}

// A state's blocks (B: of its edge to k + 1) in the system when the chunk owns it alone, else
// in the chunk's partial, at the state's place among the chunk's shared ones.
ChainSystem::StateBlocks ChainSystem::BlocksOf(const ChunkRange& c, Partial* p, int k) {
  constexpr int b = kStateDim;
  const int ng = ng_;
  if (k >= c.lo_end && k < c.hi_begin) {
    return {D_.data() + k * b * b, k + 1 < n_ ? B_.data() + k * b * b : nullptr, C_.data() + k * b * ng,
            g_.data() + k * b};
  }
  const int i = k < c.lo_end ? k - c.first : (c.lo_end - c.first) + (k - c.hi_begin);
  return {p->D.data() + i * b * b, p->B.data() + i * b * b, p->C.data() + i * b * ng, p->g.data() + i * b};
}

// The blocks of J^T J and J^T r one residual of M rows touches, in fixed-size products (M the
// residual's rows: the IMU step's 15 and the tracker's 6 and 3 are compiled, others dynamic),
// coefficient-based (lazyProduct): at 15 x 15 Eigen's blocked GEMM spends more on packing than on
// the products. D_k gets its lower triangle only: the factorisation reads nothing else.
template <int M>
void ChainSystem::Accumulate(const Residual& res, const Eigen::MatrixXd& Jd, const Eigen::VectorXd& rd,
                             const ChunkRange& chunk, Partial* eq) {
  constexpr int b = kStateDim;
  using Block = Eigen::Map<Eigen::Matrix<double, b, b>>;
  using Coupling = Eigen::Map<Eigen::Matrix<double, b, Eigen::Dynamic>>;
  using Gradient = Eigen::Map<Eigen::Matrix<double, b, 1>>;
  const int ng = ng_;
  const int m = static_cast<int>(Jd.rows());
  const Eigen::Matrix<double, M, 1> r = rd;
  const Eigen::Matrix<double, M, b> J0 = Jd.template block<M, b>(0, 0, m, b),
                                    J1 = Jd.template block<M, b>(0, b, m, b);
  // Views of the global blocks' columns: a copy of dynamic columns would allocate per residual.
  auto jg = [&](const std::array<int, 3>& g) { return Jd.middleCols(2 * b + g[1], g[2]); };
  if (res.first_state >= 0) {
    const StateBlocks s0 = BlocksOf(chunk, eq, res.first_state);
    Block(s0.D).triangularView<Eigen::Lower>() += J0.transpose().lazyProduct(J0);
    Coupling c0(s0.C, b, ng);
    for (const auto& g : res.globals)
      c0.middleCols(g[0], g[2]).noalias() += J0.transpose().lazyProduct(jg(g));
    Gradient(s0.g).noalias() += J0.transpose() * r;
    if (res.two_states) {
      const StateBlocks s1 = BlocksOf(chunk, eq, res.first_state + 1);
      Block(s1.D).triangularView<Eigen::Lower>() += J1.transpose().lazyProduct(J1);
      Block(s0.B).noalias() += J0.transpose().lazyProduct(J1);
      Coupling c1(s1.C, b, ng);
      for (const auto& g : res.globals)
        c1.middleCols(g[0], g[2]).noalias() += J1.transpose().lazyProduct(jg(g));
      Gradient(s1.g).noalias() += J1.transpose() * r;
    }
  }
  for (const auto& g : res.globals) {
    for (const auto& h : res.globals)
      eq->G.block(g[0], h[0], g[2], h[2]).noalias() += jg(g).transpose().lazyProduct(jg(h));
    eq->g.segment(eq->g.size() - ng + g[0], g[2]).noalias() += jg(g).transpose() * r;
  }
}

// d Plus(x, d) / d d at 0 of uses_[begin, end), once per assembly (a state's rotation enters
// three residuals).
void ChainSystem::PlusJacobians(int begin, int end) {
  for (int i = begin; i < end; ++i) {
    const BlockUse& u = uses_[i];
    if (u.manifold != nullptr) u.manifold->PlusJacobian(u.x, plus_.data() + u.plus);
  }
}

void ChainSystem::ClearState(int k) {
  constexpr int b = kStateDim;
  D_.middleCols<b>(k * b).setZero();
  if (k + 1 < n_) B_.middleCols<b>(k * b).setZero();
  C_.middleCols(k * ng_, ng_).setZero();
  g_.segment<b>(k * b).setZero();
}

bool ChainSystem::Evaluate(bool assemble, double* cost) {
  constexpr int b = kStateDim;
  const int ng = ng_;
  if (assemble) {
    // Sized, not cleared: each chunk clears the states it owns alone and computes their
    // PlusJacobians; this thread does so for those shared between chunks (or touched by none)
    // and for the globals, before any chunk reads them.
    D_.resize(b, b * n_);
    B_.resize(b, b * std::max(n_ - 1, 0));
    C_.resize(b, ng * n_);
    g_.resize(b * n_ + ng);
    for (const int k : common_states_) {
      ClearState(k);
      PlusJacobians(state_uses_[k], state_uses_[k + 1]);
    }
    PlusJacobians(state_uses_[n_], static_cast<int>(uses_.size()));
    G_.setZero(ng, ng);
    g_.tail(ng).setZero();
  }
  // The residuals, in the order of their first state (eval_order_), are evaluated and
  // accumulated in chunks on every core: the blocks of the states a chunk owns alone are summed
  // in place, those of its shared states and the globals' in its own small partial, added on
  // this thread in the chunks' order (RunOrdered). Either way every block is the same sum in the
  // same order, so the cost and the normal equations are the same bits whatever the threads.
  struct Chunk {
    bool ok = true;
    double cost = 0.0;
    Partial eq;
  };
  const int num_chunks = static_cast<int>(chunks_.size());
  const int threads = ResolveThreads(0, num_chunks);
  std::vector<Scratch> scratch(threads);
  *cost = 0.0;
  bool ok = true;
  RunOrdered<Chunk>(
      num_chunks, threads, 2 * threads,
      [&](int i, int worker) {
        Chunk chunk;
        const ChunkRange& c = chunks_[i];
        Scratch& s = scratch[worker];
        if (assemble) {
          for (int k = c.lo_end; k < c.hi_begin; ++k) ClearState(k);
          if (c.lo_end < c.hi_begin) PlusJacobians(state_uses_[c.lo_end], state_uses_[c.hi_begin]);
          chunk.eq = Partial(c, ng);
        }
        for (int j = c.begin; j < c.end && chunk.ok; ++j) {
          const Residual& res = residuals_[eval_order_[j]];
          double e = 0.0;
          Eigen::VectorXd& r = s.r[res.rows];  // per row count: no reallocation between kinds
          Eigen::MatrixXd& J = s.J[res.rows];
          chunk.ok = EvaluateOne(res, assemble, &s, &e, &r, &J);
          chunk.cost += e;
          if (!chunk.ok || !assemble) continue;
          switch (res.rows) {
            case 15:
              Accumulate<15>(res, J, r, c, &chunk.eq);
              break;
            case 6:
              Accumulate<6>(res, J, r, c, &chunk.eq);
              break;
            case 3:
              Accumulate<3>(res, J, r, c, &chunk.eq);
              break;
            default:
              Accumulate<Eigen::Dynamic>(res, J, r, c, &chunk.eq);
          }
        }
        return chunk;
      },
      [&](int i, Chunk&& chunk) {
        if (!chunk.ok) return ok = false;
        *cost += chunk.cost;
        if (!assemble) return true;
        const ChunkRange& c = chunks_[i];
        Partial& eq = chunk.eq;
        int local = 0;
        for (int k = c.first; k <= c.last; ++k) {
          if (k >= c.lo_end && k < c.hi_begin) continue;
          D_.middleCols<b>(k * b) += eq.D.middleCols<b>(local * b);
          if (k + 1 < n_) B_.middleCols<b>(k * b) += eq.B.middleCols<b>(local * b);
          C_.middleCols(k * ng, ng) += eq.C.middleCols(local * ng, ng);
          g_.segment<b>(k * b) += eq.g.segment<b>(local * b);
          ++local;
        }
        G_ += eq.G;
        g_.tail(ng) += eq.g.tail(ng);
        return true;
      });
  if (!ok) return false;
  if (assemble) {
    diag_.resize(b * n_ + ng);
    for (int k = 0; k < n_; ++k) diag_.segment<b>(k * b) = D_.middleCols<b>(k * b).diagonal();
    diag_.tail(ng) = G_.diagonal();
    diag_ = diag_.cwiseMax(1e-6).cwiseMin(1e32);
  }
  return std::isfinite(*cost);
}

// The chain is eliminated from both ends towards its middle state m = n/2 (a twisted block
// factorisation): side 0 takes states 0 .. m-1 forward, side 1 states n-1 .. m+1 backward,
// each with the recursion of the header (L_k, U_k, V_k) where the neighbour towards the middle
// is k + dir: the backward side's off-diagonal block is H_{k,k-1} = B_{k-1}^T, and U of the
// edge between k and k + dir is stored at that edge's index min(k, k + dir). Both sides reach
// m, whose block takes both corrections. The two sides run at once on two cores; the same
// arithmetic on one, so the factors do not depend on the number of threads.
ChainSystem::SideRange ChainSystem::Side(int side) const {
  const int m = n_ / 2;
  return side == 0 ? SideRange{0, m, 1} : SideRange{n_ - 1, n_ - 1 - m, -1};
}

template <typename F>
void ChainSystem::BothSides(const F& f) const {
  ParallelFor(2, 1, [&](int side, int, int) { f(side); });
}

// X <- L^-1 X, L the lower triangle of `lower` (b x b), by row operations on a row-major X:
// Eigen's triangular solves of these small systems cost twice as much.
template <typename Lower, typename Rows>
void ForwardSubstitute(const Lower& lower, Rows* X) {
  for (int c = 0; c < ChainSystem::kStateDim; ++c) {
    X->row(c) *= 1.0 / lower(c, c);
    for (int j = c + 1; j < ChainSystem::kStateDim; ++j) X->row(j) -= lower(j, c) * X->row(c);
  }
}

// State k's block and right-hand sides before its neighbours' corrections: Dk = D_k + mu
// diag(H)_k and X's first columns [C_k I -g_k].
void ChainSystem::FormState(int k, double mu, Block* Dk, StateRows* X) const {
  constexpr int b = kStateDim;
  const int ng = ng_;
  *Dk = D_.middleCols<b>(k * b);
  Dk->diagonal() += mu * diag_.segment<b>(k * b);
  X->leftCols(ng) = C_.middleCols(k * ng, ng);
  X->middleCols<b>(ng).setIdentity();
  X->col(ng + b) = -g_.segment<b>(k * b);
}

// The correction of state k by its eliminated neighbour p, u the U of their edge: Dk -= u^T u
// (the lower triangle), C_k -= u^T V_p and the right-hand side -= u^T z_p.
void ChainSystem::Correct(int p, const Block& u, Block* Dk, StateRows* X) const {
  constexpr int b = kStateDim;
  const int ng = ng_;
  Dk->triangularView<Eigen::Lower>() -= u.transpose().lazyProduct(u);
  X->leftCols(ng).noalias() -= u.transpose().lazyProduct(V_.middleCols(p * ng, ng));
  X->col(ng + b).noalias() -= u.transpose() * z_.segment<b>(p * b);
}

// State k's elimination once its block Dk (D_k + mu diag, less its neighbours' corrections) and
// X = [C_k I r_k H] are formed (r_k the step's right-hand side, H the off-diagonal block towards
// the middle, none for the middle state): Dk's Cholesky in place and X <- L_k^-1 X, which holds
// [V_k L_k^-1 z_k U_k]; V_k, L_k^-1 and z_k are stored. False when Dk is not positive definite.
bool ChainSystem::EliminateState(int k, Block* Dk, StateRows* X) {
  constexpr int b = kStateDim;
  const int ng = ng_;
  if (Eigen::LLT<Eigen::Ref<Block>>(*Dk).info() != Eigen::Success) return false;  // L_k in Dk's lower part
  ForwardSubstitute(*Dk, X);
  V_.middleCols(k * ng, ng) = X->leftCols(ng);
  Linv_.middleCols<b>(k * b) = X->middleCols<b>(ng);
  z_.segment<b>(k * b) = X->col(ng + b);
  return true;
}

// One side's states towards the middle: the factor and the step's forward substitution in one
// pass, each state's right-hand side -g_k - U_{k-dir}^T z_{k-dir}.
bool ChainSystem::EliminateSide(int side, double mu, Eigen::MatrixXd* s_sum, Eigen::VectorXd* ry_sum) {
  constexpr int b = kStateDim;
  const int ng = ng_;
  const SideRange r = Side(side);
  *s_sum = Eigen::MatrixXd::Zero(ng, ng);
  *ry_sum = Eigen::VectorXd::Zero(ng);
  Block Dk, Up;
  StateRows X(b, ng + b + 1 + b);
  for (int i = 0; i < r.count; ++i) {
    const int k = r.first + i * r.dir;
    FormState(k, mu, &Dk, &X);
    if (i > 0) Correct(k - r.dir, Up, &Dk, &X);
    const int e = r.Edge(k);
    if (r.dir > 0) {
      X.rightCols<b>() = B_.middleCols<b>(e * b);
    } else {
      X.rightCols<b>() = B_.middleCols<b>(e * b).transpose();
    }
    if (!EliminateState(k, &Dk, &X)) return false;
    Up = X.rightCols<b>();
    U_.middleCols<b>(e * b) = Up;
    const auto Vk = V_.middleCols(k * ng, ng);
    s_sum->noalias() += Vk.transpose().lazyProduct(Vk);
    ry_sum->noalias() += Vk.transpose() * z_.segment<b>(k * b);
  }
  return true;
}

bool ChainSystem::Factor(double mu, bool with_globals) {
  constexpr int b = kStateDim;
  const int ng = ng_;
  Linv_.resize(b, b * n_);
  U_.resize(b, b * std::max(n_ - 1, 0));
  V_.resize(b, ng * n_);
  z_.resize(b * n_);
  S_ = G_;
  ry_ = -g_.tail(ng);
  if (n_ > 0) {
    Eigen::MatrixXd s_sum[2];
    Eigen::VectorXd ry_sum[2];
    bool ok[2] = {false, false};
    BothSides([&](int side) { ok[side] = EliminateSide(side, mu, &s_sum[side], &ry_sum[side]); });
    if (!ok[0] || !ok[1]) return false;
    const int m = n_ / 2;
    Block Dm;
    StateRows X(b, ng + b + 1);
    FormState(m, mu, &Dm, &X);
    for (const int k : {m - 1, m + 1}) {  // the last state of each side: its edge to m
      if (k >= 0 && k < n_) Correct(k, U_.middleCols<b>(std::min(k, m) * b), &Dm, &X);
    }
    if (!EliminateState(m, &Dm, &X)) return false;
    const auto Vm = V_.middleCols(m * ng, ng);
    S_ -= s_sum[0] + s_sum[1];
    S_.noalias() -= Vm.transpose() * Vm;
    ry_ -= ry_sum[0] + ry_sum[1];
    ry_.noalias() -= Vm.transpose() * z_.segment<b>(m * b);
  }
  S_.diagonal() += mu * diag_.tail(ng);
  S_ = 0.5 * (S_ + S_.transpose());
  return !with_globals || ng == 0 || Eigen::LLT<Eigen::MatrixXd>(S_).info() == Eigen::Success;
}

// The back substitution from the middle state outwards on both sides: x_m = L_m^-T y_m, then
// x_k = L_k^-T (y_k - U_e x_{k+dir}); y(k) and x(k) are b-row blocks (one column for a step, ng
// for A = T^-1 C), y(k) read before x(k) is written, so x may be y's own storage.
template <typename In, typename Out>
void ChainSystem::BackSubstitute(const In& y, const Out& x) const {
  constexpr int b = kStateDim;
  using Rows = typename std::decay_t<decltype(y(0))>::PlainObject;
  const int m = n_ / 2;
  const Rows ym = y(m);
  x(m).noalias() = Linv_.middleCols<b>(m * b).transpose().lazyProduct(ym);
  BothSides([&](int side) {
    const SideRange r = Side(side);
    Rows w;
    for (int i = r.count - 1; i >= 0; --i) {
      const int k = r.first + i * r.dir;
      w = y(k);
      w.noalias() -= U_.middleCols<b>(r.Edge(k) * b).lazyProduct(x(k + r.dir));
      x(k).noalias() = Linv_.middleCols<b>(k * b).transpose().lazyProduct(w);
    }
  });
}

// With z and -g_y - sum_k V_k^T z_k from Factor: S d_y = that, then the back substitution of
// y_k = z_k - V_k d_y.
Eigen::VectorXd ChainSystem::Step() const {
  constexpr int b = kStateDim;
  const int ng = ng_;
  Eigen::VectorXd d(b * n_ + ng);
  const Eigen::VectorXd dy = ng > 0 ? Eigen::VectorXd(S_.llt().solve(ry_)) : Eigen::VectorXd();
  d.tail(ng) = dy;
  if (n_ == 0) return d;
  BackSubstitute(
      [&](int k) {
        Eigen::Matrix<double, b, 1> w = z_.segment<b>(k * b);
        if (ng > 0) w.noalias() -= V_.middleCols(k * ng, ng) * dy;
        return w;
      },
      [&](int k) { return d.segment<b>(k * b); });
  return d;
}

void ChainSystem::Plus(const Eigen::VectorXd& d) {
  std::vector<double> out;
  for (const BlockUse& u : uses_) {
    const double* delta =
        d.data() + (u.state < 0 ? kStateDim * n_ + u.column : u.state * kStateDim + u.column);
    if (u.manifold != nullptr) {
      out.resize(u.ambient);
      u.manifold->Plus(u.x, delta, out.data());
      std::copy(out.begin(), out.end(), u.x);
    } else {
      for (int i = 0; i < u.ambient; ++i) u.x[i] += delta[i];
    }
  }
}

std::vector<double> ChainSystem::Values() const {
  std::vector<double> v;
  for (const BlockUse& u : uses_) v.insert(v.end(), u.x, u.x + u.ambient);
  return v;
}

void ChainSystem::SetValues(const std::vector<double>& v) {
  size_t i = 0;
  for (const BlockUse& u : uses_) {
    std::copy(v.begin() + i, v.begin() + i + u.ambient, u.x);
    i += u.ambient;
  }
}

double ChainSystem::GradientMaxNorm() const { return g_.size() == 0 ? 0.0 : g_.lpNorm<Eigen::Infinity>(); }

bool ChainSystem::DampedStep(double mu, Eigen::VectorXd* d) {
  if (!Factor(mu, true)) return false;
  *d = Step();
  return true;
}

double ChainSystem::ModelDecrease(const Eigen::VectorXd& d, double mu) const {
  return -0.5 * g_.dot(d) + 0.5 * mu * diag_.dot(d.cwiseAbs2());
}

ChainSummary ChainSystem::Solve(const ChainSolveOptions& opt, const RunHooks& hooks, const Progress* stage) {
  hooks.CheckInterrupt();
  ChainSummary s;
  auto report = [&](int iteration, double cost) {
    hooks.CheckInterrupt();
    hooks.ReportIteration(stage, iteration, opt.max_iterations, cost);
  };
  double cost = 0.0;
  if (!Evaluate(true, &cost)) {
    s.failed = true;
    s.message = "the cost is not finite at the start";
    return s;
  }
  s.initial_cost = s.final_cost = cost;
  report(0, cost);
  const LevenbergMarquardtOutcome lm = LevenbergMarquardt(*this, cost, opt, report);
  s.iterations = lm.iterations;
  s.final_cost = lm.final_cost;
  s.converged = lm.converged;
  s.message = lm.message;
  return s;
}

MarginalInformation ChainSystem::Marginal(const std::vector<double*>& interest, const ScoreTimes* times) {
  MarginalInformation m;
  double cost = 0.0;
  if (!Evaluate(true, &cost)) throw std::runtime_error("ChainSystem::Marginal: the cost is not finite");
  // The interest columns within the globals, and the other globals (nuisance).
  std::vector<int> ci, cn;
  std::vector<bool> is_interest(ng_, false);
  int n_interest = 0;
  for (const double* x : interest) {
    const auto it = std::find_if(uses_.begin(), uses_.end(), [&](const BlockUse& u) { return u.x == x; });
    if (it == uses_.end() || it->state >= 0)
      throw std::logic_error("ChainSystem::Marginal: not a global block");
    m.columns[x] = {n_interest, it->tangent};
    n_interest += it->tangent;
    for (int c = 0; c < it->tangent; ++c) {
      ci.push_back(it->column + c);
      is_interest[it->column + c] = true;
    }
  }
  for (int c = 0; c < ng_; ++c) {
    if (!is_interest[c]) cn.push_back(c);
  }
  const int ni = static_cast<int>(ci.size()), nn = static_cast<int>(cn.size());
  auto sub = [](const Eigen::MatrixXd& X, const std::vector<int>& rows, const std::vector<int>& cols) {
    Eigen::MatrixXd Y(rows.size(), cols.size());
    for (size_t i = 0; i < rows.size(); ++i)
      for (size_t j = 0; j < cols.size(); ++j) Y(i, j) = X(rows[i], cols[j]);
    return Y;
  };
  m.gradient.resize(ni);
  for (int i = 0; i < ni; ++i) m.gradient[i] = g_[kStateDim * n_ + ci[i]];
  Eigen::MatrixXd K;  // S_NN^-1 S_NI: the other globals' fit to the interest ones
  if (!Factor(0.0, false)) {
    m.nuisance_determined = false;
    m.S = sub(G_, ci, ci);
  } else {
    m.S = sub(S_, ci, ci);
    if (nn > 0) {
      const Eigen::LLT<Eigen::MatrixXd> llt(sub(S_, cn, cn));
      if (llt.info() != Eigen::Success) {
        m.nuisance_determined = false;
      } else {
        K = llt.solve(sub(S_, cn, ci));
        m.S -= sub(S_, ci, cn) * K;
      }
    }
  }
  m.S = 0.5 * (m.S + m.S.transpose());
  const bool scores = times != nullptr && m.nuisance_determined;
  if (scores) {
    // A = T^-1 C over the states, in V's storage: A_m = L_m^-T V_m, then outwards
    // A_k = L_k^-T (V_k - U_e A_{k+dir}).
    if (n_ > 0) {
      auto v = [&](int k) { return V_.middleCols(k * ng_, ng_); };
      BackSubstitute(v, v);
    }
    m.score_jacobian.resize(num_rows_, ni);
  }
  // Release the normal equations before the rows x interest matrix fills.
  D_.resize(0, 0);
  B_.resize(0, 0);
  Linv_.resize(0, 0);
  m.residuals.resize(num_rows_);
  // The rows of every residual (Ceres' order), filled in chunks on every core: each chunk writes
  // its own rows.
  std::vector<int> first_row(residuals_.size() + 1, 0);
  for (size_t i = 0; i < residuals_.size(); ++i) first_row[i + 1] = first_row[i] + residuals_[i].rows;
  std::vector<Scratch> scratch(ResolveThreads(0, static_cast<int>(residuals_.size())));
  ParallelFor(static_cast<int>(residuals_.size()), kChunk, [&](int begin, int end, int worker) {
    Scratch& s = scratch[worker];
    Eigen::MatrixXd Je;
    for (int i = begin; i < end; ++i) {
      const Residual& res = residuals_[i];
      const int row = first_row[i];
      double c = 0.0;
      Eigen::VectorXd& r = s.r[res.rows];
      Eigen::MatrixXd& J = s.J[res.rows];
      if (!EvaluateOne(res, scores, &s, &c, &r, &J))
        throw std::runtime_error("ChainSystem::Marginal: residual not finite");
      m.residuals.segment(row, res.rows) = r;
      if (!scores) continue;
      // The efficient score Jacobian: the interest columns minus their fit by every nuisance
      // column (the states through A, the other globals through K).
      Je.setZero(res.rows, ng_);
      for (const auto& g : res.globals) Je.middleCols(g[0], g[2]) = J.middleCols(2 * kStateDim + g[1], g[2]);
      const int k = res.first_state;
      if (k >= 0) Je.noalias() -= J.leftCols(kStateDim).lazyProduct(V_.middleCols(k * ng_, ng_));
      if (res.two_states)
        Je.noalias() -= J.middleCols(kStateDim, kStateDim).lazyProduct(V_.middleCols((k + 1) * ng_, ng_));
      for (int c2 = 0; c2 < ni; ++c2) m.score_jacobian.block(row, c2, res.rows, 1) = Je.col(ci[c2]);
      for (int j = 0; j < nn && K.size() > 0; ++j)
        m.score_jacobian.middleRows(row, res.rows) -= Je.col(cn[j]) * K.row(j);
    }
  });
  if (scores) {
    m.weighted_residuals = m.residuals;
    SetMiddleTerm(*times, &m);
  }
  return m;
}

}  // namespace eurocalib::solvers::groundtruth
