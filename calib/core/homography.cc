#include "calib/core/homography.h"

#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/LU>

namespace eurocalib {
namespace {

// Centroid c and mean absolute deviation s per axis (as cv::findHomography normalises): the
// normalised point is (p - c) / s.
bool Normalisation(const std::vector<Eigen::Vector2d>& p, Eigen::Vector2d* c, Eigen::Vector2d* s) {
  const double n = static_cast<double>(p.size());
  *c = Eigen::Vector2d::Zero();
  for (const auto& q : p) *c += q;
  *c /= n;
  *s = Eigen::Vector2d::Zero();
  for (const auto& q : p) *s += (q - *c).cwiseAbs();
  *s /= n;
  return s->minCoeff() > std::numeric_limits<double>::epsilon();
}

}  // namespace

// In normalised coordinates b' = (b - cb) / sb, m' = (m - cm) / sm the homography G (G(2,2) = 1;
// the normalised centroid maps to a finite point, so this gauge always exists) is first the
// linear least-squares solution of G [b', 1] x m' = 0 (two equations per point, exact with four
// points), then Gauss-Newton on the residuals in pixels, r_i = sm .* (pi(G [b'_i, 1]) - m'_i),
// whose minimiser is that of the image distances above. Finally H = Tm^-1 G Tb, scaled to
// H(2,2) = 1.
bool FitHomography(const std::vector<Eigen::Vector2d>& board, const std::vector<Eigen::Vector2d>& image,
                   Eigen::Matrix3d* H) {
  const int n = static_cast<int>(board.size());
  if (n < 4 || static_cast<int>(image.size()) != n) return false;
  Eigen::Vector2d cb, sb, cm, sm;
  if (!Normalisation(board, &cb, &sb) || !Normalisation(image, &cm, &sm)) return false;
  // Linear start: for each point, [x y 1 0 0 0 -u x -u y] g = u and [0 0 0 x y 1 -v x -v y] g = v.
  using Matrix8d = Eigen::Matrix<double, 8, 8>;
  using Vector8d = Eigen::Matrix<double, 8, 1>;
  Matrix8d AtA = Matrix8d::Zero();
  Vector8d Atb = Vector8d::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d b = (board[i] - cb).cwiseQuotient(sb), m = (image[i] - cm).cwiseQuotient(sm);
    Vector8d ru, rv;
    ru << b.x(), b.y(), 1, 0, 0, 0, -m.x() * b.x(), -m.x() * b.y();
    rv << 0, 0, 0, b.x(), b.y(), 1, -m.y() * b.x(), -m.y() * b.y();
    AtA += ru * ru.transpose() + rv * rv.transpose();
    Atb += ru * m.x() + rv * m.y();
  }
  const Eigen::FullPivLU<Matrix8d> lu(AtA);
  if (!lu.isInvertible()) return false;
  Vector8d g = lu.solve(Atb);
  if (n > 4) {
    // Gauss-Newton on the pixel residuals; the start is close (the data fit a homography to a
    // fraction of a pixel), so a few steps converge. A step that does not lower the cost ends it.
    auto cost = [&](const Vector8d& h, Matrix8d* JtJ, Vector8d* Jtr) {
      double c = 0;
      if (JtJ) JtJ->setZero(), Jtr->setZero();
      for (int i = 0; i < n; ++i) {
        const Eigen::Vector2d b = (board[i] - cb).cwiseQuotient(sb), m = (image[i] - cm).cwiseQuotient(sm);
        const double w = 1.0 / (h[6] * b.x() + h[7] * b.y() + 1.0);
        const double u = (h[0] * b.x() + h[1] * b.y() + h[2]) * w,
                     v = (h[3] * b.x() + h[4] * b.y() + h[5]) * w;
        const double ru = sm.x() * (u - m.x()), rv = sm.y() * (v - m.y());
        c += ru * ru + rv * rv;
        if (!JtJ) continue;
        Vector8d ju, jv;
        ju << b.x() * w, b.y() * w, w, 0, 0, 0, -b.x() * w * u, -b.y() * w * u;
        jv << 0, 0, 0, b.x() * w, b.y() * w, w, -b.x() * w * v, -b.y() * w * v;
        ju *= sm.x();
        jv *= sm.y();
        *JtJ += ju * ju.transpose() + jv * jv.transpose();
        *Jtr += ju * ru + jv * rv;
      }
      return c;
    };
    Matrix8d JtJ;
    Vector8d Jtr;
    double c = cost(g, &JtJ, &Jtr);
    for (int iter = 0; iter < 20; ++iter) {
      const Vector8d step = JtJ.ldlt().solve(-Jtr);
      if (!step.allFinite()) break;
      Matrix8d JtJ2;
      Vector8d Jtr2;
      const double c2 = cost(g + step, &JtJ2, &Jtr2);
      if (!(c2 < c)) break;
      g += step;
      const bool small = c - c2 <= 1e-15 * c || step.norm() <= 1e-14 * g.norm();
      c = c2;
      JtJ = JtJ2;
      Jtr = Jtr2;
      if (small) break;
    }
  }
  Eigen::Matrix3d G;
  G << g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], 1.0;
  Eigen::Matrix3d Tb, Tm_inv;
  Tb << 1 / sb.x(), 0, -cb.x() / sb.x(), 0, 1 / sb.y(), -cb.y() / sb.y(), 0, 0, 1;
  Tm_inv << sm.x(), 0, cm.x(), 0, sm.y(), cm.y(), 0, 0, 1;
  const Eigen::Matrix3d out = Tm_inv * G * Tb;
  if (!out.allFinite() || std::abs(out(2, 2)) < std::numeric_limits<double>::min()) return false;
  *H = out / out(2, 2);
  return true;
}

}  // namespace eurocalib
