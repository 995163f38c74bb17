// Camera calibration on synthetic corners: truth -> noise -> solve -> compare.
#include "calib/solvers/camera_calibration.h"

#include <iostream>
#include <map>
#include <random>

#include <gtest/gtest.h>

#include <ceres/ceres.h>

#include "calib/camera/reprojection_cost.h"
#include "calib/core/manifolds.h"
#include "calib/solvers/camera_calibration_bundle.h"
#include "calib/solvers/pose_init.h"

namespace eurocalib::solvers {
namespace {

// Kalibr AprilGrid geometry (calib/io/target_yaml.h), written out here so this test does not
// depend on the io module.
std::vector<Eigen::Vector3d> AprilGridPoints(int tag_cols, int tag_rows, double size, double spacing) {
  std::vector<Eigen::Vector3d> pts;
  for (int r = 0; r < 2 * tag_rows; ++r) {
    for (int c = 0; c < 2 * tag_cols; ++c) {
      pts.emplace_back((c / 2) * (1 + spacing) * size + (c % 2) * size,
                       (r / 2) * (1 + spacing) * size + (r % 2) * size, 0.0);
    }
  }
  return pts;
}

CameraModel TrueCamera(CameraModelType type, int which) {
  CameraModel m;
  m.type = type;
  m.width = 752;
  m.height = 480;
  if (type == CameraModelType::kPinholeRadtan) {
    m.params = which == 0 ? std::array<double, 8>{458.654,     457.296,    367.215,    248.375,
                                                  -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05}
                          : std::array<double, 8>{457.587,     456.134,    379.999,     255.238,
                                                  -0.28368365, 0.07451284, -0.00010473, -3.55590700e-05};
  } else {
    m.params = which == 0 ? std::array<double, 8>{350.0, 351.0, 370.0, 245.0, -0.01, 0.02, -0.01, 0.002}
                          : std::array<double, 8>{352.0, 350.5, 380.0, 250.0, -0.012, 0.018, -0.008, 0.001};
  }
  return m;
}

Rigid3d TrueCam1FromCam0() {
  return Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.012, Eigen::Vector3d(0.3, -0.8, 0.5).normalized())),
                 Eigen::Vector3d(-0.110, 0.0004, -0.0008));
}

struct Synthetic {
  std::vector<CameraModel> cameras;
  Rigid3d cam1_from_cam0;
  std::vector<Eigen::Vector3d> points;
  std::vector<CameraObservations> obs;
  std::map<TimestampNs, Rigid3d> cam0_from_target;  // true pose of every frame, by stamp
};

// Views of the target from 0.7-2.2 m, tilted up to ~40 degrees, spread over the field of view;
// corners outside the image are dropped (partial views), Gaussian pixel noise of sigma_px.
Synthetic MakeSynthetic(CameraModelType type, int num_frames, double sigma_px, unsigned seed,
                        double outlier_fraction = 0.0) {
  Synthetic s;
  s.cameras = {TrueCamera(type, 0), TrueCamera(type, 1)};
  s.cam1_from_cam0 = TrueCam1FromCam0();
  s.points = AprilGridPoints(6, 6, 0.088, 0.3);
  const Eigen::Vector3d centre = 0.5 * (s.points.front() + s.points.back());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(-1, 1);
  std::normal_distribution<double> noise(0, sigma_px);
  std::uniform_real_distribution<double> u01(0, 1);
  for (int c = 0; c < 2; ++c) {
    s.obs.push_back({"cam" + std::to_string(c), 752, 480, {}});
  }
  std::vector<std::vector<TimestampNs>> t(2);
  std::vector<std::vector<int>> ids(2);
  std::vector<std::vector<Eigen::Vector2d>> uvs(2);
  for (int f = 0; f < num_frames; ++f) {
    const double d = 0.7 + 1.5 * u01(rng);
    const Eigen::Vector3d at(0.7 * d * uni(rng), 0.45 * d * uni(rng), d);
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(0.7 * uni(rng), Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(0.7 * uni(rng), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(M_PI * uni(rng), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    const Rigid3d cam0_from_target(Eigen::Quaterniond(R), at - R * centre);
    const TimestampNs stamp = 1'000'000'000LL + f * 50'000'000LL;
    s.cam0_from_target[stamp] = cam0_from_target;
    for (int c = 0; c < 2; ++c) {
      const Rigid3d cam_from_target = c == 0 ? cam0_from_target : s.cam1_from_cam0 * cam0_from_target;
      std::vector<int> fid;
      std::vector<Eigen::Vector2d> fuv;
      for (size_t j = 0; j < s.points.size(); ++j) {
        Eigen::Vector2d uv;
        if (!s.cameras[c].Project(cam_from_target * s.points[j], &uv)) continue;
        if (uv.x() < 0 || uv.y() < 0 || uv.x() > 751 || uv.y() > 479) continue;
        uv += Eigen::Vector2d(noise(rng), noise(rng));
        if (u01(rng) < outlier_fraction) uv += Eigen::Vector2d(15 + 10 * u01(rng), -12);
        fid.push_back(static_cast<int>(j));
        fuv.push_back(uv);
      }
      if (fid.size() < 12) continue;
      for (size_t j = 0; j < fid.size(); ++j) {
        t[c].push_back(stamp);
        ids[c].push_back(fid[j]);
        uvs[c].push_back(fuv[j]);
      }
    }
  }
  for (int c = 0; c < 2; ++c) {
    auto& d = s.obs[c].detections;
    d.t_ns = t[c];
    d.corner_id = ids[c];
    d.uv.resize(uvs[c].size(), 2);
    for (size_t i = 0; i < uvs[c].size(); ++i) d.uv.row(i) = uvs[c][i].transpose();
  }
  return s;
}

// Largest |pi_est(ray) - uv| over the rays of the true model through the observed corners.
double MaxProjectionDifference(const CameraModel& truth, const CameraModel& est, const Eigen::MatrixX2d& uv) {
  double worst = 0;
  for (int i = 0; i < uv.rows(); ++i) {
    Eigen::Vector3d ray;
    if (!truth.Unproject(uv.row(i).transpose(), &ray)) continue;
    Eigen::Vector2d a, b;
    truth.Project(ray, &a);
    est.Project(ray, &b);
    worst = std::max(worst, (a - b).norm());
  }
  return worst;
}

void ExpectRecovered(const Synthetic& s, const CameraCalibrationResult& r, double max_sigmas,
                     double max_projection_px = 0.1) {
  ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
  for (int c = 0; c < 2; ++c) {
    for (int k = 0; k < 8; ++k) {
      const double err = r.cameras[c].model.params[k] - s.cameras[c].params[k];
      EXPECT_LT(std::abs(err), max_sigmas * r.cameras[c].stats.intrinsics_std[k])
          << "cam" << c << " param " << k << " err " << err << " std "
          << r.cameras[c].stats.intrinsics_std[k];
    }
    EXPECT_LT(MaxProjectionDifference(s.cameras[c], r.cameras[c].model, s.obs[c].detections.uv),
              max_projection_px);
  }
  // The reported extrinsic uncertainty is honest: errors within max_sigmas of it per axis.
  const Eigen::Vector3d t_err = r.cameras[1].cam_from_cam0.translation - s.cam1_from_cam0.translation;
  const Eigen::AngleAxisd r_err(r.cameras[1].cam_from_cam0.rotation * s.cam1_from_cam0.rotation.inverse());
  for (int k = 0; k < 3; ++k) {
    EXPECT_LT(std::abs(t_err[k]), max_sigmas * r.cameras[1].translation_std[k]) << "translation axis " << k;
    EXPECT_LT(std::abs(r_err.angle() * r_err.axis()[k]), max_sigmas * r.cameras[1].rotation_std[k])
        << "rotation axis " << k;
  }
  EXPECT_LT(RotationDifferenceDeg(r.cameras[1].cam_from_cam0, s.cam1_from_cam0), /*max_deg=*/0.01);
  EXPECT_LT((r.cameras[1].cam_from_cam0.translation - s.cam1_from_cam0.translation).norm(), /*max_m=*/1e-4);
}

// Honest uncertainty, statistically: over independent noise draws the errors divided by the
// reported standard deviations have an RMS of 1 (for 12 runs x 3 axes the RMS of a unit normal
// lies in [0.75, 1.25] with probability ~0.99). A per-run "within k sigma" check cannot see a
// std that is off by a factor 2; this can.
TEST(CameraCalibration, ReportedStandardDeviationsMatchTheErrorSpread) {
  const int kRuns = 12;
  double rot = 0, trans = 0, intr = 0;
  int n_rot = 0, n_trans = 0, n_intr = 0;
  for (int seed = 100; seed < 100 + kRuns; ++seed) {
    const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 40, 0.3, seed);
    const auto r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
    ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
    const Eigen::AngleAxisd dr(r.cameras[1].cam_from_cam0.rotation * s.cam1_from_cam0.rotation.inverse());
    const Eigen::Vector3d phi = dr.angle() * dr.axis();  // cam_from_cam0 = Exp(phi) * truth
    const Eigen::Vector3d dt = r.cameras[1].cam_from_cam0.translation - s.cam1_from_cam0.translation;
    for (int k = 0; k < 3; ++k) {
      rot += std::pow(phi[k] / r.cameras[1].rotation_std[k], 2), ++n_rot;
      trans += std::pow(dt[k] / r.cameras[1].translation_std[k], 2), ++n_trans;
    }
    for (int c = 0; c < 2; ++c) {
      for (int k = 0; k < 8; ++k) {
        intr += std::pow(
            (r.cameras[c].model.params[k] - s.cameras[c].params[k]) / r.cameras[c].stats.intrinsics_std[k],
            2),
            ++n_intr;
      }
    }
  }
  const double rms_rot = std::sqrt(rot / n_rot), rms_trans = std::sqrt(trans / n_trans),
               rms_intr = std::sqrt(intr / n_intr);
  std::cout << "RMS of error / reported std: rotation " << rms_rot << ", translation " << rms_trans
            << ", intrinsics " << rms_intr << "\n";
  EXPECT_NEAR(rms_rot, 1.0, 0.25);
  EXPECT_NEAR(rms_trans, 1.0, 0.25);
  EXPECT_NEAR(rms_intr, 1.0, 0.25);
}

// The eight independent runs (seeds 200-207) both projection-uncertainty tests judge: each map is
// checked against its own counterpart of the same runs, so they are calibrated once.
const std::vector<std::pair<Synthetic, CameraCalibrationResult>>& UncertaintyRuns() {
  static const auto* runs = [] {
    auto* v = new std::vector<std::pair<Synthetic, CameraCalibrationResult>>;
    for (unsigned seed = 200; seed < 208; ++seed) {
      Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 40, 0.3, seed);
      CameraCalibrationResult r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
      v->emplace_back(std::move(s), std::move(r));
    }
    return v;
  }();
  return *runs;
}

// The projection uncertainty map states the RMS of the real error of projecting a point tied to
// the frames: q at distance d in camera c of the true rig, carried into every used frame with the
// true target poses and back with the estimated ones (averaged), projected by the estimated
// camera: e = |q' - q|. Over independent runs E[e^2] / std^2 = 1; grid points of one run are
// strongly correlated, so the RMS over 8 runs is only good to about +-0.35.
TEST(CameraCalibration, ProjectionUncertaintyMatchesTheErrorOfPointsTiedToTheFrames) {
  double sum = 0;
  int n = 0;
  for (const auto& [s, r] : UncertaintyRuns()) {
    ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
    for (int c = 0; c < 2; ++c) {
      const ProjectionUncertainty& u = r.cameras[c].projection_uncertainty;
      ASSERT_EQ(u.std_px.cols(), 60);
      ASSERT_TRUE(u.median_px > 0 && u.median_px <= u.p95_px && u.p95_px <= u.max_px) << u.median_px;
      EXPECT_GT(u.distance_m, 0.7);
      EXPECT_LT(u.distance_m, 2.2);
      const Rigid3d true_cam_from_cam0 = c == 0 ? Rigid3d() : s.cam1_from_cam0;
      for (int i = 0; i < u.std_px.rows(); i += 4) {
        for (int j = 0; j < u.std_px.cols(); j += 4) {
          if (!std::isfinite(u.std_px(i, j))) continue;
          const Eigen::Vector2d q(u.grid_u[j], u.grid_v[i]);
          Eigen::Vector3d ray;
          ASSERT_TRUE(s.cameras[c].Unproject(q, &ray));
          const Eigen::Vector3d p0 = true_cam_from_cam0.Inverse() * (u.distance_m * ray.normalized());
          Eigen::Vector3d mean = Eigen::Vector3d::Zero();
          int frames = 0;
          for (size_t f = 0; f < r.frame_t_ns.size(); ++f) {
            if (!r.frame_used[f]) continue;
            mean += r.cam0_from_target[f] * (s.cam0_from_target.at(r.frame_t_ns[f]).Inverse() * p0);
            ++frames;
          }
          Eigen::Vector2d q_est;
          ASSERT_TRUE(r.cameras[c].model.Project(r.cameras[c].cam_from_cam0 * (mean / frames), &q_est));
          sum += (q_est - q).squaredNorm() / (u.std_px(i, j) * u.std_px(i, j));
          ++n;
        }
      }
    }
  }
  const double rms = std::sqrt(sum / n);
  std::cout << "RMS of projection error / stated uncertainty: " << rms << " over " << n << " grid points\n";
  EXPECT_NEAR(rms, 1.0, 0.35);
}

// The intrinsics-only map states the RMS of the raw error a user sees on swapping the estimated
// intrinsics for the true ones: q unprojected by the true camera, projected by the estimated one,
// nothing fitted. Same statistics as above; the map is also larger than the frame-tied one at
// infinity on average (a principal-point shift counts in full), which is why both are stated.
TEST(CameraCalibration, IntrinsicsOnlyUncertaintyMatchesTheRawProjectionError) {
  double sum = 0, ratio_to_tied = 0;
  int n = 0;
  for (const auto& [s, r] : UncertaintyRuns()) {
    ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
    for (int c = 0; c < 2; ++c) {
      const ProjectionUncertainty& u = r.cameras[c].projection_uncertainty_intrinsics_only;
      ASSERT_EQ(u.std_px.cols(), 60);
      ASSERT_TRUE(u.median_px > 0 && u.median_px <= u.p95_px && u.p95_px <= u.max_px) << u.median_px;
      EXPECT_TRUE(std::isinf(u.distance_m));
      ratio_to_tied += u.median_px / r.cameras[c].projection_uncertainty_infinity.median_px / 16;
      for (int i = 0; i < u.std_px.rows(); i += 4) {
        for (int j = 0; j < u.std_px.cols(); j += 4) {
          if (!std::isfinite(u.std_px(i, j))) continue;
          const Eigen::Vector2d q(u.grid_u[j], u.grid_v[i]);
          Eigen::Vector3d ray;
          ASSERT_TRUE(s.cameras[c].Unproject(q, &ray));
          Eigen::Vector2d q_est;
          ASSERT_TRUE(r.cameras[c].model.Project(ray, &q_est));
          sum += (q_est - q).squaredNorm() / (u.std_px(i, j) * u.std_px(i, j));
          ++n;
        }
      }
    }
  }
  const double rms = std::sqrt(sum / n);
  std::cout << "RMS of raw projection error / intrinsics-only uncertainty: " << rms << " over " << n
            << " grid points; intrinsics-only / frame-tied at infinity (median) " << ratio_to_tied << "\n";
  EXPECT_NEAR(rms, 1.0, 0.35);
  EXPECT_GT(ratio_to_tied, 1.0);
}

TEST(CameraCalibration, RecoversRadtanStereoRig) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 150, 0.1, 1);
  CameraCalibrationOptions options;
  const auto r = CalibrateCameras(s.obs, s.points, options);
  ExpectRecovered(s, r, /*max_sigmas=*/4.0);
  for (int c = 0; c < 2; ++c) {
    EXPECT_NEAR(r.cameras[c].stats.reprojection_rms_px, 0.1 * std::sqrt(2.0), 0.01)
        << "sigma 0.1 px per axis";
    EXPECT_EQ(r.cameras[c].stats.corners_rejected, 0) << "clean data keeps every corner";
  }
  EXPECT_NEAR(r.residual_sigma_px, 0.1, 0.01);
}

TEST(CameraCalibration, RecoversEquidistantStereoRig) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeEqui, 150, 0.1, 2);
  CameraCalibrationOptions options;
  options.model = CameraModelType::kPinholeEqui;
  ExpectRecovered(s, CalibrateCameras(s.obs, s.points, options), /*max_sigmas=*/4.0);
}

TEST(CameraCalibration, RejectsGrossOutliers) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 150, 0.1, 3, /*outlier_fraction=*/0.01);
  const auto r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
  ExpectRecovered(s, r, /*max_sigmas=*/4.0, /*max_projection_px=*/0.2);
  // Every displaced corner (>= 15 px) must be flagged.
  for (size_t i = 0; i < r.obs_inlier.size(); ++i) {
    if (r.obs_inlier[i]) EXPECT_LT(r.obs_residual.row(i).norm(), 3.0);
  }
  EXPECT_GT(r.cameras[0].stats.corners_rejected + r.cameras[1].stats.corners_rejected, 0);
}

TEST(CameraCalibration, IsDeterministic) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 30, 0.3, 4);
  const auto a = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
  const auto b = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
  for (int c = 0; c < 2; ++c) EXPECT_EQ(a.cameras[c].model.params, b.cameras[c].model.params);
  EXPECT_EQ(a.covariance, b.covariance);
}

TEST(CameraCalibration, TooFewFramesIsReported) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 2, 0.3, 5);
  const auto r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
  EXPECT_FALSE(r.trust.usable());
}

TEST(CameraCalibration, PoorCoverageIsReported) {
  // Only corners in the left fifth of cam0 and cam1.
  Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 80, 0.3, 6);
  for (auto& cam : s.obs) {
    io::Detections kept;
    std::vector<Eigen::Vector2d> uv;
    for (size_t i = 0; i < cam.detections.t_ns.size(); ++i) {
      if (cam.detections.uv(i, 0) > 150) continue;
      kept.t_ns.push_back(cam.detections.t_ns[i]);
      kept.corner_id.push_back(cam.detections.corner_id[i]);
      uv.push_back(cam.detections.uv.row(i).transpose());
    }
    kept.uv.resize(uv.size(), 2);
    for (size_t i = 0; i < uv.size(); ++i) kept.uv.row(i) = uv[i].transpose();
    cam.detections = kept;
  }
  const auto r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions());
  ASSERT_FALSE(r.trust.usable());
  bool coverage = false;
  for (const auto& p : r.trust.problems) coverage = coverage || p.find("coverage") != std::string::npos;
  EXPECT_TRUE(coverage) << r.BriefReport();
}

TEST(CameraCalibration, UnknownCornerIdThrows) {
  Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 5, 0.3, 7);
  s.obs[0].detections.corner_id[3] = 999;
  EXPECT_THROW(CalibrateCameras(s.obs, s.points, CameraCalibrationOptions()), std::invalid_argument);
}

TEST(CameraCalibration, HooksSeeEveryStageAndInterruptStopsTheRun) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 20, 0.3, 10);
  std::vector<Progress> seen;
  RunHooks hooks;
  hooks.progress = [&seen](const Progress& p) { seen.push_back(p); };
  const auto r = CalibrateCameras(s.obs, s.points, CameraCalibrationOptions(), hooks);
  ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
  // Each stage is announced once (iteration -1), in the order of stage_seconds, then its solves'
  // iterations follow with their costs.
  std::vector<std::string> starts;
  for (const Progress& p : seen) {
    EXPECT_EQ(p.num_stages,
              7);  // index, cameras, extrinsics, robust, least squares, covariance, uncertainty
    if (p.iteration < 0) {
      EXPECT_EQ(p.stage_index, static_cast<int>(starts.size()));
      starts.push_back(p.stage);
    } else {
      EXPECT_GT(p.max_iterations, 0);
      EXPECT_GE(p.cost, 0.0);
    }
  }
  ASSERT_EQ(starts.size(), r.stage_seconds.size());
  for (size_t i = 0; i < starts.size(); ++i) EXPECT_EQ(starts[i], r.stage_seconds[i].first);
  EXPECT_GT(seen.size(), starts.size() + 10) << "Ceres iterations are reported";
  // An interrupt requested during the run stops it with the one exception.
  int polls = 0;
  hooks.interrupted = [&polls] { return ++polls > 20; };
  EXPECT_THROW(CalibrateCameras(s.obs, s.points, CameraCalibrationOptions(), hooks), Interrupted);
}

// The joint problem from a perturbed start (truth + errors of a few px, mrad and cm), as blocks
// of camera_calibration_bundle.h, and the same problem as Ceres blocks.
struct JointProblem {
  std::vector<camera_ba::Block> blocks;
  std::vector<std::array<double, 8>> k;
  std::array<double, 4> q{};
  std::array<double, 3> t{};
  std::vector<std::array<double, 6>> poses;
  camera_ba::BundleParameters Parameters() {
    camera_ba::BundleParameters x;
    for (auto& kc : k) x.intrinsics.push_back(kc.data());
    x.rotation = {nullptr, q.data()};
    x.translation = {nullptr, t.data()};
    for (auto& p : poses) x.poses.push_back(p.data());
    return x;
  }
};

JointProblem MakeJointProblem(const Synthetic& s) {
  JointProblem j;
  std::mt19937 rng(11);
  std::normal_distribution<double> n01(0, 1);
  for (int c = 0; c < 2; ++c) {
    auto k = s.cameras[c].params;
    for (int i = 0; i < 4; ++i) k[i] += 3.0 * n01(rng);
    for (int i = 4; i < 8; ++i) k[i] += 0.01 * n01(rng);
    j.k.push_back(k);
  }
  const Eigen::Quaterniond q =
      Eigen::Quaterniond(Eigen::AngleAxisd(0.003, Eigen::Vector3d(1, 2, 3).normalized())) *
      s.cam1_from_cam0.rotation;
  j.q = {q.x(), q.y(), q.z(), q.w()};
  for (int i = 0; i < 3; ++i) j.t[i] = s.cam1_from_cam0.translation[i] + 0.005 * n01(rng);
  std::map<TimestampNs, int> frame_of;
  for (const auto& [stamp, pose] : s.cam0_from_target) {
    frame_of[stamp] = static_cast<int>(j.poses.size());
    std::array<double, 6> x;
    const Eigen::AngleAxisd aa(pose.rotation);
    const Eigen::Vector3d w = aa.angle() * aa.axis();
    for (int i = 0; i < 3; ++i) x[i] = w[i] + 0.01 * n01(rng);
    for (int i = 0; i < 3; ++i) x[3 + i] = pose.translation[i] + 0.01 * n01(rng);
    j.poses.push_back(x);
  }
  for (int c = 0; c < 2; ++c) {
    const auto& d = s.obs[c].detections;
    std::map<int, camera_ba::Block> by_frame;
    for (size_t i = 0; i < d.t_ns.size(); ++i) {
      camera_ba::Block& b = by_frame[frame_of.at(d.t_ns[i])];
      b.camera = c;
      b.frame = frame_of.at(d.t_ns[i]);
      b.corners.push_back({s.cameras[c].type, s.points[d.corner_id[i]], d.uv.row(i).transpose()});
    }
    for (auto& [f, b] : by_frame) j.blocks.push_back(std::move(b));
  }
  return j;
}

// Ceres' solve of the joint problem as CalibrateCameras ran it before it had its own solver
// (DENSE_SCHUR, the poses eliminated, the same tolerances), and the standard deviations of the
// intrinsics and the extrinsic tangent [phi, t] at its minimum.
std::vector<double> CeresSolveAndStd(JointProblem* j, double huber_px) {
  ceres::Problem problem;
  for (const camera_ba::Block& b : j->blocks) {
    auto* cost =
        new FrameTargetReprojectionCost(CameraModelType::kPinholeRadtan, b.camera > 0, huber_px, b.corners);
    if (b.camera == 0) {
      problem.AddResidualBlock(cost, nullptr, j->k[0].data(), j->poses[b.frame].data());
    } else {
      problem.AddResidualBlock(cost, nullptr, j->k[1].data(), j->poses[b.frame].data(), j->q.data(),
                               j->t.data());
    }
  }
  problem.SetManifold(j->q.data(), NewRotationManifold());
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_SCHUR;
  so.num_threads = 1;
  so.function_tolerance = so.parameter_tolerance = 1e-10;
  so.gradient_tolerance = 1e-12;
  so.max_num_iterations = 100;
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (auto& p : j->poses) ordering->AddElementToGroup(p.data(), 0);
  for (double* p : {j->k[0].data(), j->k[1].data(), j->q.data(), j->t.data()})
    ordering->AddElementToGroup(p, 1);
  so.linear_solver_ordering.reset(ordering);
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  EXPECT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  ceres::Covariance covariance{ceres::Covariance::Options()};
  std::vector<std::pair<const double*, const double*>> pairs;
  for (const double* p : {j->k[0].data(), j->k[1].data(), j->q.data(), j->t.data()}) pairs.emplace_back(p, p);
  EXPECT_TRUE(covariance.Compute(pairs, &problem));
  const double sigma2 = 2 * summary.final_cost / (summary.num_residuals - summary.num_effective_parameters);
  std::vector<double> std_dev;
  for (const auto& [p, size] : std::vector<std::pair<const double*, int>>{
           {j->k[0].data(), 8}, {j->k[1].data(), 8}, {j->q.data(), 3}, {j->t.data(), 3}}) {
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> C(size, size);
    covariance.GetCovarianceBlockInTangentSpace(p, p, C.data());
    for (int i = 0; i < size; ++i) std_dev.push_back(std::sqrt(sigma2 * C(i, i)));
  }
  return std_dev;
}

TEST(CameraCalibrationBundle, ReachesCeresMinimumWithAndWithoutTheRobustLoss) {
  // Difference of the two minima, in the parameters' std (both solves stop at 1e-10 relative
  // cost change; they agree to about 1e-13 std).
  constexpr double kMaxStds = 1e-6;
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 40, 0.3, 21, /*outlier_fraction=*/0.01);
  for (double huber_px : {1.0, 0.0}) {
    JointProblem ceres_j = MakeJointProblem(s), ours = ceres_j;
    const std::vector<double> std_dev = CeresSolveAndStd(&ceres_j, huber_px);
    camera_ba::BundleOptions o;
    o.huber_px = huber_px;
    const camera_ba::BundleSummary summary = camera_ba::SolveBundle(
        CameraModelType::kPinholeRadtan, 2, ours.blocks, ours.Parameters(), o, {}, nullptr);
    ASSERT_FALSE(summary.failed) << summary.message;
    EXPECT_LT(summary.final_cost, summary.initial_cost);
    std::vector<double> diff;
    for (int c = 0; c < 2; ++c)
      for (int i = 0; i < 8; ++i) diff.push_back(ours.k[c][i] - ceres_j.k[c][i]);
    const Eigen::Quaterniond qa(ours.q[3], ours.q[0], ours.q[1], ours.q[2]);
    const Eigen::Quaterniond qb(ceres_j.q[3], ceres_j.q[0], ceres_j.q[1], ceres_j.q[2]);
    const Eigen::AngleAxisd dq(qa * qb.conjugate());  // the left perturbation of the manifold
    for (int i = 0; i < 3; ++i) diff.push_back(dq.angle() * dq.axis()[i]);
    for (int i = 0; i < 3; ++i) diff.push_back(ours.t[i] - ceres_j.t[i]);
    double worst = 0.0;
    for (size_t i = 0; i < diff.size(); ++i) {
      EXPECT_LT(std::abs(diff[i]), kMaxStds * std_dev[i]) << "huber " << huber_px << " parameter " << i;
      worst = std::max(worst, std::abs(diff[i]) / std_dev[i]);
    }
    std::cout << "huber " << huber_px << " px: largest difference from Ceres' minimum " << worst << " std, "
              << summary.iterations << " iterations\n";
  }
}

TEST(CameraCalibrationBundle, IsTheSameBitsForAnyThreadCount) {
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 40, 0.3, 22);
  JointProblem one = MakeJointProblem(s), three = one;
  camera_ba::BundleOptions o;
  o.huber_px = 1.0;
  o.num_threads = 1;
  camera_ba::SolveBundle(CameraModelType::kPinholeRadtan, 2, one.blocks, one.Parameters(), o, {}, nullptr);
  o.num_threads = 3;
  camera_ba::SolveBundle(CameraModelType::kPinholeRadtan, 2, three.blocks, three.Parameters(), o, {},
                         nullptr);
  EXPECT_EQ(one.k, three.k);
  EXPECT_EQ(one.q, three.q);
  EXPECT_EQ(one.t, three.t);
  EXPECT_EQ(one.poses, three.poses);
}

TEST(FocalFromHomographies, ExactOnNoiseFreeViews) {
  CameraModel pin = TrueCamera(CameraModelType::kPinholeRadtan, 0);
  pin.params = {460.0, 455.0, 375.5, 239.5, 0, 0, 0, 0};
  const Synthetic s = MakeSynthetic(CameraModelType::kPinholeRadtan, 10, 0.0, 8);
  // Re-project the same ids with a distortion-free camera, from fresh poses.
  std::vector<Eigen::Matrix3d> Hs;
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> uni(-1, 1);
  for (int f = 0; f < 8; ++f) {
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(0.5 * uni(rng), Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(0.5 * uni(rng), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    const Rigid3d T(Eigen::Quaterniond(R), Eigen::Vector3d(-0.3, 0.3, 1.2));
    std::vector<Eigen::Vector2d> uv;
    for (const auto& X : s.points) {
      Eigen::Vector2d p;
      ASSERT_TRUE(pin.Project(T * X, &p));
      uv.push_back(p);
    }
    auto H = EstimateTargetHomography(uv, s.points);
    ASSERT_TRUE(H.has_value());
    Hs.push_back(*H);
  }
  double fu, fv;
  ASSERT_TRUE(FocalFromHomographies(Hs, 375.5, 239.5, &fu, &fv));
  EXPECT_NEAR(fu, 460.0, /*px=*/0.05);
  EXPECT_NEAR(fv, 455.0, /*px=*/0.05);
}

}  // namespace
}  // namespace eurocalib::solvers
