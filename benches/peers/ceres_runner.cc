// Ceres peer: optimise a g2o pose graph (SE2 or SE3:QUAT) minimising g2o's own edge
// errors, and print one JSON line.
//
//   bash benches/peers/build.sh
//   benches/peers/build/ceres_runner DATA.g2o [--threads 1] [--max-iterations 100]
//       [--function-tolerance 1e-6] [--output OUT.g2o] [--report]
//       [--sparse-backend SUITE_SPARSE|EIGEN_SPARSE|CX_SPARSE]
//
// Errors ("g2o" convention), with D = Xi^-1 * Xj and E = Z^-1 * D:
//   EDGE_SE2:       e = (E.x, E.y, wrap(E.theta))                      (g2o EdgeSE2)
//   EDGE_SE3:QUAT:  e = (E.t, E.q.vec), E.q sign-flipped so that w >= 0 (g2o toVectorMQT)
// whitened as r = U e with Omega = U^T U (Cholesky of the file's information), so that
// |r|^2 = e^T Omega e and chi2 = 2 * Ceres cost. Quaternions (x, y, z, w as in the file)
// live on EigenQuaternionManifold; 2D angles are plain parameters (the error wraps them).
// The first pose is constant. LM + SPARSE_NORMAL_CHOLESKY, gradient_tolerance 1e-10,
// parameter_tolerance 1e-8, other options at Ceres' defaults.
// "iterations" = num_successful_steps + num_unsuccessful_steps (= iterations.size() - 1,
// which counts the initial evaluation as iteration 0).
// "solve_seconds" = wall time around ceres::Solve (preprocessing + minimiser).
// Threads: Ceres' num_threads and OMP_THREAD_LIMIT (for CHOLMOD) = --threads; the BLAS
// is Debian's serial OpenBLAS (install.sh).
#include <ceres/ceres.h>
#include <ceres/version.h>
#include <glog/logging.h>
#include <sys/resource.h>
#include <unistd.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "limit_threads.h"

namespace {

struct Vertex {
  double t[3] = {0, 0, 0};     // x, y, (z)       ; 2D: t = {x, y, theta}
  double q[4] = {0, 0, 0, 1};  // qx, qy, qz, qw  ; 3D only
};

struct Edge {
  int i, j;            // indices into the vertex vector
  std::vector<double> z;  // 2D: dx dy dth ; 3D: x y z qx qy qz qw
  Eigen::MatrixXd sqrt_info;  // U with U^T U = information
  std::string line;    // original text, echoed by --output
};

struct Graph {
  bool is3d = false;
  std::vector<int> ids;  // file id of each vertex, in file order
  std::vector<Vertex> vertices;
  std::vector<Edge> edges;
};

// Reads VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT; other tags are ignored.
Graph ReadG2o(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open " + path);
  Graph g;
  std::map<int, int> index;
  struct RawEdge { int a, b; std::vector<double> z, info; std::string line; };
  std::vector<RawEdge> raw;
  std::string line, tag;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    if (!(s >> tag)) continue;
    bool v2 = tag == "VERTEX_SE2", v3 = tag == "VERTEX_SE3:QUAT";
    bool e2 = tag == "EDGE_SE2", e3 = tag == "EDGE_SE3:QUAT";
    if (!(v2 || v3 || e2 || e3)) continue;
    if (v3 || e3) g.is3d = true;
    if (v2 || v3) {
      int id;
      Vertex v;
      if (v2) s >> id >> v.t[0] >> v.t[1] >> v.t[2];
      else s >> id >> v.t[0] >> v.t[1] >> v.t[2] >> v.q[0] >> v.q[1] >> v.q[2] >> v.q[3];
      if (!s) throw std::runtime_error("bad line: " + line);
      if (v3) Eigen::Map<Eigen::Quaterniond>(v.q).normalize();
      index[id] = static_cast<int>(g.vertices.size());
      g.ids.push_back(id);
      g.vertices.push_back(v);
    } else {
      RawEdge e;
      e.z.resize(e2 ? 3 : 7);
      e.info.resize(e2 ? 6 : 21);
      s >> e.a >> e.b;
      for (double& x : e.z) s >> x;
      for (double& x : e.info) s >> x;
      if (!s) throw std::runtime_error("bad line: " + line);
      e.line = line;
      raw.push_back(std::move(e));
    }
  }
  if (g.vertices.empty()) throw std::runtime_error(path + ": no vertices");
  for (RawEdge& r : raw) {
    auto a = index.find(r.a), b = index.find(r.b);
    if (a == index.end() || b == index.end())
      throw std::runtime_error("edge to a missing vertex: " + r.line);
    const int n = g.is3d ? 6 : 3;
    Eigen::MatrixXd info(n, n);
    for (int row = 0, k = 0; row < n; ++row)
      for (int col = row; col < n; ++col, ++k) info(row, col) = info(col, row) = r.info[k];
    Eigen::LLT<Eigen::MatrixXd> llt(info);
    if (llt.info() != Eigen::Success)
      throw std::runtime_error("information not positive definite: " + r.line);
    Edge e{a->second, b->second, std::move(r.z), llt.matrixU(), std::move(r.line)};
    if (g.is3d) Eigen::Map<Eigen::Quaterniond>(e.z.data() + 3).normalize();
    g.edges.push_back(std::move(e));
  }
  return g;
}

template <typename T>
T WrapAngle(const T& a) {  // to [-pi, pi)
  using std::floor;
  const T two_pi(2.0 * M_PI);
  return a - two_pi * floor((a + T(M_PI)) / two_pi);
}

struct Se2Error {
  Se2Error(const Edge& e) : z(e.z[0], e.z[1], e.z[2]), U(e.sqrt_info) {}
  template <typename T>
  bool operator()(const T* xi, const T* xj, T* r) const {
    // D = Xi^-1 Xj, E = Z^-1 D
    const T ci = cos(xi[2]), si = sin(xi[2]);
    const T dx = xj[0] - xi[0], dy = xj[1] - xi[1];
    const T Dx = ci * dx + si * dy, Dy = -si * dx + ci * dy;
    const double cz = std::cos(z[2]), sz = std::sin(z[2]);
    Eigen::Matrix<T, 3, 1> e(cz * (Dx - z[0]) + sz * (Dy - z[1]),
                             -sz * (Dx - z[0]) + cz * (Dy - z[1]),
                             WrapAngle(xj[2] - xi[2] - z[2]));
    Eigen::Map<Eigen::Matrix<T, 3, 1>> res(r);
    res = U.cast<T>() * e;
    return true;
  }
  Eigen::Vector3d z;
  Eigen::Matrix3d U;
};

struct Se3Error {
  Se3Error(const Edge& e) : tz(e.z[0], e.z[1], e.z[2]), qz(e.z[6], e.z[3], e.z[4], e.z[5]),
                            U(e.sqrt_info) {}
  template <typename T>
  bool operator()(const T* ti_, const T* qi_, const T* tj_, const T* qj_, T* r) const {
    using V3 = Eigen::Matrix<T, 3, 1>;
    Eigen::Map<const V3> ti(ti_), tj(tj_);
    Eigen::Map<const Eigen::Quaternion<T>> qi(qi_), qj(qj_);  // unit (manifold)
    const Eigen::Quaternion<T> qi_inv = qi.conjugate();
    const V3 t_d = qi_inv * V3(tj - ti);  // D = Xi^-1 Xj
    const Eigen::Quaternion<T> q_d = qi_inv * qj;
    const Eigen::Quaternion<T> qz_inv = qz.conjugate().cast<T>();
    const V3 t_e = qz_inv * V3(t_d - tz.cast<T>());  // E = Z^-1 D
    Eigen::Quaternion<T> q_e = qz_inv * q_d;
    if (q_e.w() < T(0)) q_e.coeffs() = -q_e.coeffs();
    Eigen::Matrix<T, 6, 1> e;
    e << t_e, q_e.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> res(r);
    res = U.cast<T>() * e;
    return true;
  }
  Eigen::Vector3d tz;
  Eigen::Quaterniond qz;
  Eigen::Matrix<double, 6, 6> U;
};

void WriteG2o(const Graph& g, const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw std::runtime_error("cannot write " + path);
  for (size_t k = 0; k < g.vertices.size(); ++k) {
    const Vertex& v = g.vertices[k];
    if (g.is3d) {
      Eigen::Quaterniond q(v.q[3], v.q[0], v.q[1], v.q[2]);
      q.normalize();
      std::fprintf(f, "VERTEX_SE3:QUAT %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", g.ids[k],
                   v.t[0], v.t[1], v.t[2], q.x(), q.y(), q.z(), q.w());
    } else {
      std::fprintf(f, "VERTEX_SE2 %d %.17g %.17g %.17g\n", g.ids[k], v.t[0], v.t[1],
                   WrapAngle(v.t[2]));
    }
  }
  for (const Edge& e : g.edges) std::fprintf(f, "%s\n", e.line.c_str());
  std::fclose(f);
}

}  // namespace

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  std::string input, output;
  int threads = 1, max_iterations = 100;
  double function_tolerance = 1e-6;
  std::string backend = "SUITE_SPARSE";  // or EIGEN_SPARSE, CX_SPARSE
  bool report = false;  // --report: Ceres' FullReport on stderr
  for (int k = 1; k < argc; ++k) {
    std::string a = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++k];
    };
    if (a == "--threads") threads = std::stoi(next());
    else if (a == "--max-iterations") max_iterations = std::stoi(next());
    else if (a == "--function-tolerance") function_tolerance = std::stod(next());
    else if (a == "--output") output = next();
    else if (a == "--report") report = true;
    else if (a == "--sparse-backend") backend = next();
    else if (!a.empty() && a[0] != '-' && input.empty()) input = a;
    else { std::fprintf(stderr, "usage: %s INPUT [--threads N] [--max-iterations N] "
                        "[--function-tolerance X] [--output OUT.g2o] [--sparse-backend B] [--report]\n", argv[0]); return 2; }
  }
  if (input.empty()) { std::fprintf(stderr, "missing INPUT\n"); return 2; }
  LimitOpenMpThreads(threads, argv);

  Graph g;
  try { g = ReadG2o(input); } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }

  ceres::EigenQuaternionManifold quaternion_manifold;
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  for (Edge& e : g.edges) {
    Vertex &vi = g.vertices[e.i], &vj = g.vertices[e.j];
    if (g.is3d) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<Se3Error, 6, 3, 4, 3, 4>(new Se3Error(e)), nullptr,
          vi.t, vi.q, vj.t, vj.q);
    } else {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Se2Error, 3, 3, 3>(new Se2Error(e)),
                               nullptr, vi.t, vj.t);
    }
  }
  if (g.is3d) {
    for (Vertex& v : g.vertices)
      if (problem.HasParameterBlock(v.q)) problem.SetManifold(v.q, &quaternion_manifold);
  }
  Vertex& first = g.vertices[0];
  if (problem.HasParameterBlock(first.t)) problem.SetParameterBlockConstant(first.t);
  if (g.is3d && problem.HasParameterBlock(first.q)) problem.SetParameterBlockConstant(first.q);

  ceres::Solver::Options options;
  options.minimizer_type = ceres::TRUST_REGION;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  if (!ceres::StringToSparseLinearAlgebraLibraryType(backend,
                                                     &options.sparse_linear_algebra_library_type)) {
    std::fprintf(stderr, "unknown --sparse-backend %s\n", backend.c_str());
    return 2;
  }
  options.num_threads = threads;
  options.max_num_iterations = max_iterations;
  options.function_tolerance = function_tolerance;
  options.gradient_tolerance = 1e-10;
  options.parameter_tolerance = 1e-8;
  options.logging_type = ceres::SILENT;
  std::string why;
  if (!options.IsValid(&why)) { std::fprintf(stderr, "error: %s\n", why.c_str()); return 1; }

  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(options, &problem, &summary);
  const double solve_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  if (report) {
    for (const ceres::IterationSummary& it : summary.iterations)
      std::fprintf(stderr, "iter %3d  chi2 %.9e  change %+.3e  radius %.2e  %s\n", it.iteration,
                   2 * it.cost, 2 * it.cost_change, it.trust_region_radius,
                   it.step_is_successful ? "ok" : "rejected");
    std::fprintf(stderr, "%s\n", summary.FullReport().c_str());
  }
  if (!output.empty()) WriteG2o(g, output);
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf(
      "{\"library\": \"ceres\", \"version\": \"%s\", \"dataset\": \"%s\", \"convention\": \"g2o\", "
      "\"poses\": %zu, \"edges\": %zu, \"initial_chi2\": %.17g, \"final_chi2\": %.17g, "
      "\"iterations\": %d, \"successful_steps\": %d, \"unsuccessful_steps\": %d, "
      "\"solve_seconds\": %.9g, \"minimizer_seconds\": %.9g, \"preprocessor_seconds\": %.9g, "
      "\"termination\": \"%s\", \"linear_solver\": \"%s\", \"sparse_backend\": \"%s\", "
      "\"threads\": %d, \"peak_rss_mb\": %.3f}\n",
      CERES_VERSION_STRING, input.substr(input.find_last_of('/') + 1).c_str(), g.vertices.size(),
      g.edges.size(), 2.0 * summary.initial_cost, 2.0 * summary.final_cost,
      summary.num_successful_steps + summary.num_unsuccessful_steps, summary.num_successful_steps,
      summary.num_unsuccessful_steps, solve_seconds, summary.minimizer_time_in_seconds,
      summary.preprocessor_time_in_seconds,
      ceres::TerminationTypeToString(summary.termination_type),
      ceres::LinearSolverTypeToString(summary.linear_solver_type_used),
      ceres::SparseLinearAlgebraLibraryTypeToString(summary.sparse_linear_algebra_library_type),
      summary.num_threads_used, usage.ru_maxrss / 1024.0);
  return summary.IsSolutionUsable() ? 0 : 1;
}
