// Ceres peer for bundle adjustment: solve a BAL file with an autodiffed Snavely residual and
// print one JSON line with the fields of `sextant ba --json`.
//
//   bash benches/peers/build.sh
//   benches/peers/build/ceres_ba_runner FILE.txt [--linear-solver DENSE_SCHUR|SPARSE_SCHUR|ITERATIVE_SCHUR]
//       [--threads 1] [--max-iterations 50] [--function-tolerance 1e-6] [--report]
//
// Residual (the BAL camera; Agarwal, Snavely, Seitz & Szeliski 2010): P = R(w) X + t,
// p = -P.xy / P.z, r = f (1 + k1 |p|^2 + k2 |p|^4) p - observed, on the camera's nine
// parameters (plain vector, as in `sextant ba`) and the point. No loss, no normalisation
// or perturbation of the file, nothing held constant. LM, the points in elimination group 0
// and the cameras in group 1, ITERATIVE_SCHUR with SCHUR_JACOBI; other options at Ceres'
// defaults (max_num_iterations 50, function_tolerance 1e-6).
// "iterations" = successful + unsuccessful steps; "solve_seconds" = wall time of Solve.
#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <ceres/version.h>
#include <glog/logging.h>
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "limit_threads.h"

namespace {

struct Observation {
  int camera, point;
  double x, y;
};

struct Bal {
  std::vector<Observation> observations;
  std::vector<double> cameras;  // 9 per camera
  std::vector<double> points;   // 3 per point
};

bool ReadBal(const std::string& path, Bal* bal) {
  FILE* f = std::fopen(path.c_str(), "r");
  if (!f) return false;
  int nc = 0, np = 0, no = 0;
  bool ok = std::fscanf(f, "%d %d %d", &nc, &np, &no) == 3 && nc >= 0 && np >= 0 && no >= 0;
  for (int k = 0; ok && k < no; ++k) {
    Observation o{};
    ok = std::fscanf(f, "%d %d %lf %lf", &o.camera, &o.point, &o.x, &o.y) == 4 &&
         o.camera >= 0 && o.camera < nc && o.point >= 0 && o.point < np;
    bal->observations.push_back(o);
  }
  bal->cameras.resize(9 * static_cast<size_t>(nc));
  for (double& v : bal->cameras) ok = ok && std::fscanf(f, "%lf", &v) == 1;
  bal->points.resize(3 * static_cast<size_t>(np));
  for (double& v : bal->points) ok = ok && std::fscanf(f, "%lf", &v) == 1;
  std::fclose(f);
  return ok;
}

struct Snavely {
  explicit Snavely(double x, double y) : x(x), y(y) {}
  template <typename T>
  bool operator()(const T* camera, const T* point, T* residual) const {
    T p[3];
    ceres::AngleAxisRotatePoint(camera, point, p);
    for (int k = 0; k < 3; ++k) p[k] += camera[3 + k];
    const T px = -p[0] / p[2], py = -p[1] / p[2];
    const T r2 = px * px + py * py;
    const T scale = camera[6] * (T(1) + r2 * (camera[7] + camera[8] * r2));
    residual[0] = scale * px - x;
    residual[1] = scale * py - y;
    return true;
  }
  double x, y;
};

double SumSquares(const Bal& bal) {
  double sum = 0;
  for (const Observation& o : bal.observations) {
    double r[2];
    Snavely(o.x, o.y)(&bal.cameras[9 * o.camera], &bal.points[3 * o.point], r);
    sum += r[0] * r[0] + r[1] * r[1];
  }
  return sum;
}

}  // namespace

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  std::string input, solver = "SPARSE_SCHUR";
  int threads = 1, max_iterations = 50;
  double function_tolerance = 1e-6;
  bool report = false;
  for (int k = 1; k < argc; ++k) {
    std::string a = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++k];
    };
    if (a == "--threads") threads = std::stoi(next());
    else if (a == "--linear-solver") solver = next();
    else if (a == "--max-iterations") max_iterations = std::stoi(next());
    else if (a == "--function-tolerance") function_tolerance = std::stod(next());
    else if (a == "--report") report = true;
    else if (!a.empty() && a[0] != '-' && input.empty()) input = a;
    else { std::fprintf(stderr, "usage: %s FILE [--linear-solver S] [--threads N] [--max-iterations N] "
                        "[--function-tolerance X] [--report]\n", argv[0]); return 2; }
  }
  if (input.empty()) { std::fprintf(stderr, "missing FILE\n"); return 2; }
  LimitOpenMpThreads(threads, argv);
  const auto start = std::chrono::steady_clock::now();
  Bal bal;
  if (!ReadBal(input, &bal)) { std::fprintf(stderr, "error: cannot read %s\n", input.c_str()); return 1; }
  const double initial_rms = std::sqrt(SumSquares(bal) / bal.observations.size());

  ceres::Problem problem;
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (const Observation& o : bal.observations) {
    double* camera = &bal.cameras[9 * o.camera];
    double* point = &bal.points[3 * o.point];
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<Snavely, 2, 9, 3>(new Snavely(o.x, o.y)), nullptr, camera,
        point);
    ordering->AddElementToGroup(point, 0);
    ordering->AddElementToGroup(camera, 1);
  }
  ceres::Solver::Options options;
  options.minimizer_type = ceres::TRUST_REGION;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  if (!ceres::StringToLinearSolverType(solver, &options.linear_solver_type)) {
    std::fprintf(stderr, "unknown --linear-solver %s\n", solver.c_str());
    return 2;
  }
  options.preconditioner_type = ceres::SCHUR_JACOBI;
  options.linear_solver_ordering.reset(ordering);
  options.num_threads = threads;
  options.max_num_iterations = max_iterations;
  options.function_tolerance = function_tolerance;
  options.logging_type = ceres::SILENT;
  std::string why;
  if (!options.IsValid(&why)) { std::fprintf(stderr, "error: %s\n", why.c_str()); return 1; }
  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(options, &problem, &summary);
  const auto t1 = std::chrono::steady_clock::now();
  if (report) std::fprintf(stderr, "%s\n", summary.FullReport().c_str());
  const double final_rms = std::sqrt(SumSquares(bal) / bal.observations.size());
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf(
      "{\"library\": \"ceres\", \"version\": \"%s\", \"cameras\": %zu, \"points\": %zu, "
      "\"observations\": %zu, \"initial_cost\": %.17g, \"final_cost\": %.17g, "
      "\"initial_rms\": %.17g, \"final_rms\": %.17g, \"iterations\": %d, "
      "\"solve_seconds\": %.9g, \"total_seconds\": %.9g, \"termination\": \"%s\", "
      "\"linear_solver\": \"%s\", \"threads\": %d, \"peak_rss_mb\": %.3f}\n",
      CERES_VERSION_STRING, bal.cameras.size() / 9, bal.points.size() / 3,
      bal.observations.size(), summary.initial_cost, summary.final_cost, initial_rms, final_rms,
      summary.num_successful_steps + summary.num_unsuccessful_steps,
      std::chrono::duration<double>(t1 - t0).count(),
      std::chrono::duration<double>(t1 - start).count(),
      ceres::TerminationTypeToString(summary.termination_type),
      ceres::LinearSolverTypeToString(summary.linear_solver_type_used), summary.num_threads_used,
      usage.ru_maxrss / 1024.0);
  return summary.IsSolutionUsable() ? 0 : 1;
}
