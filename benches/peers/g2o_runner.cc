// g2o peer, source build: optimise a g2o pose graph (SE2 or SE3:QUAT) with g2o's own
// Gauss-Newton or Levenberg-Marquardt, and print one JSON line. The twin of g2o_runner.py
// (the g2opy wheel) on a g2o built from source by build_g2o.sh, outside this repository.
//
//   bash benches/peers/build_g2o.sh
//   benches/peers/build-g2o/g2o_runner DATA.g2o [--algorithm gn|lm] [--max-iterations 100]
//       [--relative-tolerance 1e-6] [--linear-solver cholmod|eigen] [--output OUT.g2o]
//       [--verbose]
//
// - Errors: g2o's EdgeSE2 / EdgeSE3 ("g2o" convention, as sextant --error g2o and the Ceres
//   runner); chi2 = sum over all edges of computeError() then chi2() = e^T Omega e.
// - Solver: the fixed-size block solvers BlockSolver_3_2 (2D; 3x3 pose blocks) and
//   BlockSolver_6_3 (3D; 6x6), on LinearSolverCholmod (default: supernodal CHOLMOD with
//   g2o's AMD ordering of the block structure, Debian's SuiteSparse 5.12) or
//   LinearSolverEigen (Eigen's SimplicialLLT, the wheel's solver).
// - The file must have its vertices (compare.py writes sextant's start for edges-only files;
//   g2o_runner.py can chain them itself). The anchor is held fixed: the file's FIX vertices
//   if any, else the vertex with the smallest id.
// - Stopping: exactly as g2o_runner.py: g2o's SparseOptimizerTerminateAction as a
//   post-iteration action with gain threshold tol / (1 - tol), i.e. stop after an iteration
//   whose chi2 decrease is in [0, tol * chi2_prev] (compared between consecutive
//   iterations, so at least 2 run), else after --max-iterations, or when LM finds no
//   decrease. "iterations" is optimize()'s return value.
// - Single thread: g2o without OpenMP (G2O_USE_OPENMP=OFF); Debian's CHOLMOD runs OpenMP
//   teams that only OMP_THREAD_LIMIT bounds, read at start-up, so without that variable the
//   runner sets it to 1 and re-executes itself (as ceres_runner does).
// - solve_seconds = initializeOptimization() + optimize() (steady clock); loading excluded.
#include <g2o/config.h>
#include <g2o/core/block_solver.h>
#include <g2o/core/factory.h>
#include <g2o/core/optimization_algorithm_gauss_newton.h>
#include <g2o/core/optimization_algorithm_levenberg.h>
#include <g2o/core/sparse_optimizer.h>
#include <g2o/core/sparse_optimizer_terminate_action.h>
#include <g2o/solvers/eigen/linear_solver_eigen.h>
#include <g2o/stuff/macros.h>
#ifdef G2O_HAVE_CHOLMOD
#include <g2o/solvers/cholmod/linear_solver_cholmod.h>
#endif
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#ifndef G2O_SOURCE_COMMIT
#define G2O_SOURCE_COMMIT "unknown"
#endif

G2O_USE_TYPE_GROUP(slam2d);
G2O_USE_TYPE_GROUP(slam3d);

namespace {

bool Is3d(const std::string& path) {
  std::ifstream in(path);
  std::string tag, line;
  while (std::getline(in, line)) {
    tag = line.substr(0, line.find_first_of(" \t"));
    if (tag == "VERTEX_SE3:QUAT" || tag == "EDGE_SE3:QUAT") return true;
    if (tag == "VERTEX_SE2" || tag == "EDGE_SE2") return false;
  }
  throw std::runtime_error(path + ": no VERTEX/EDGE SE2 or SE3:QUAT line");
}

template <typename Traits>
std::unique_ptr<g2o::Solver> MakeSolver(const std::string& linear, std::string* name) {
  using Block = g2o::BlockSolver<Traits>;
  std::unique_ptr<typename Block::LinearSolverType> ls;
  if (linear == "eigen") {
    ls = std::make_unique<g2o::LinearSolverEigen<typename Block::PoseMatrixType>>();
    *name = "LinearSolverEigen";
#ifdef G2O_HAVE_CHOLMOD
  } else if (linear == "cholmod") {
    ls = std::make_unique<g2o::LinearSolverCholmod<typename Block::PoseMatrixType>>();
    *name = "LinearSolverCholmod";
#endif
  } else {
    throw std::runtime_error("unknown or unavailable --linear-solver " + linear);
  }
  return std::make_unique<Block>(std::move(ls));
}

void LimitOpenMpThreads(char** argv) {
  if (std::getenv("OMP_THREAD_LIMIT")) return;
  setenv("OMP_THREAD_LIMIT", "1", 1);
  execv("/proc/self/exe", argv);
  std::perror("execv /proc/self/exe");  // carry on without the limit
}

double Chi2(g2o::SparseOptimizer& opt) {
  double chi = 0;
  for (g2o::HyperGraph::Edge* he : opt.edges()) {
    auto* e = static_cast<g2o::OptimizableGraph::Edge*>(he);
    e->computeError();
    chi += e->chi2();
  }
  return chi;
}

}  // namespace

int main(int argc, char** argv) {
  std::string input, output, algorithm = "gn";
#ifdef G2O_HAVE_CHOLMOD
  std::string linear = "cholmod";
#else
  std::string linear = "eigen";
#endif
  int max_iterations = 100;
  double tol = 1e-6;
  bool verbose = false;
  for (int k = 1; k < argc; ++k) {
    std::string a = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++k];
    };
    if (a == "--algorithm") algorithm = next();
    else if (a == "--max-iterations") max_iterations = std::stoi(next());
    else if (a == "--relative-tolerance") tol = std::stod(next());
    else if (a == "--linear-solver") linear = next();
    else if (a == "--output") output = next();
    else if (a == "--verbose") verbose = true;
    else if (!a.empty() && a[0] != '-' && input.empty()) input = a;
    else {
      std::fprintf(stderr, "usage: %s INPUT [--algorithm gn|lm] [--max-iterations N] "
                   "[--relative-tolerance X] [--linear-solver cholmod|eigen] [--output OUT.g2o] "
                   "[--verbose]\n", argv[0]);
      return 2;
    }
  }
  if (input.empty() || (algorithm != "gn" && algorithm != "lm") || !(tol >= 0 && tol < 1)) {
    std::fprintf(stderr, "need INPUT, --algorithm gn|lm and a tolerance in [0, 1)\n");
    return 2;
  }

  LimitOpenMpThreads(argv);
  g2o::SparseOptimizer opt;
  std::string linear_name, block_name;
  bool three_d;
  try {
    three_d = Is3d(input);
    std::unique_ptr<g2o::Solver> solver;
    if (three_d) {
      solver = MakeSolver<g2o::BlockSolverTraits<6, 3>>(linear, &linear_name);
      block_name = "BlockSolver_6_3";
    } else {
      solver = MakeSolver<g2o::BlockSolverTraits<3, 2>>(linear, &linear_name);
      block_name = "BlockSolver_3_2";
    }
    if (algorithm == "gn")
      opt.setAlgorithm(new g2o::OptimizationAlgorithmGaussNewton(std::move(solver)));
    else
      opt.setAlgorithm(new g2o::OptimizationAlgorithmLevenberg(std::move(solver)));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  const auto t_load = std::chrono::steady_clock::now();
  if (!opt.load(input.c_str()) || opt.vertices().empty()) {
    std::fprintf(stderr, "error: g2o could not load %s (edges-only files need a start)\n",
                 input.c_str());
    return 1;
  }
  const double load_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_load).count();
  std::vector<int> fixed;
  for (const auto& kv : opt.vertices())
    if (static_cast<g2o::OptimizableGraph::Vertex*>(kv.second)->fixed()) fixed.push_back(kv.first);
  if (fixed.empty()) {
    int anchor = std::min_element(opt.vertices().begin(), opt.vertices().end(),
                                  [](const auto& a, const auto& b) { return a.first < b.first; })
                     ->first;
    static_cast<g2o::OptimizableGraph::Vertex*>(opt.vertex(anchor))->setFixed(true);
    fixed.push_back(anchor);
  }
  std::sort(fixed.begin(), fixed.end());
  opt.setVerbose(verbose);
  g2o::SparseOptimizerTerminateAction stop;  // outlives opt's use of it (removed below)
  stop.setGainThreshold(tol / (1.0 - tol));
  opt.addPostIterationAction(&stop);
  const double initial_chi2 = Chi2(opt);

  const auto t0 = std::chrono::steady_clock::now();
  if (!opt.initializeOptimization()) {
    std::fprintf(stderr, "error: initializeOptimization() failed\n");
    return 1;
  }
  const auto t1 = std::chrono::steady_clock::now();
  const int iterations = opt.optimize(max_iterations);
  const auto t2 = std::chrono::steady_clock::now();
  if (iterations < 0) {
    std::fprintf(stderr, "error: optimize() failed to start\n");
    return 1;
  }
  const char* termination = opt.terminate()                 ? "relative_decrease"
                            : iterations >= max_iterations ? "max_iterations"
                                                           : "algorithm_stopped";
  opt.removePostIterationAction(&stop);
  const double final_chi2 = Chi2(opt);
  if (!output.empty()) {  // g2o's own writer, at full precision
    std::ofstream out(output);
    out.precision(17);
    if (!out || !opt.save(out)) std::fprintf(stderr, "error: cannot write %s\n", output.c_str());
  }
  std::string fixed_json;
  for (int id : fixed) fixed_json += (fixed_json.empty() ? "" : ", ") + std::to_string(id);
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf(
      "{\"library\": \"g2o\", \"version\": \"%s\", \"build\": \"source\", \"dataset\": "
      "\"%s\", \"convention\": \"g2o\", \"algorithm\": \"%s\", \"optimization_algorithm\": "
      "\"%s\", \"block_solver\": \"%s\", \"linear_solver\": \"%s\", \"start\": \"file\", "
      "\"fixed\": [%s], \"poses\": %zu, \"edges\": %zu, \"initial_chi2\": %.17g, "
      "\"final_chi2\": %.17g, \"iterations\": %d, \"termination\": \"%s\", "
      "\"solve_seconds\": %.9g, \"optimize_seconds\": %.9g, \"initialize_seconds\": %.9g, "
      "\"load_seconds\": %.9g, \"peak_rss_mb\": %.3f, \"threads\": 1}\n",
      G2O_SOURCE_COMMIT, input.substr(input.find_last_of('/') + 1).c_str(), algorithm.c_str(),
      algorithm == "gn" ? "OptimizationAlgorithmGaussNewton" : "OptimizationAlgorithmLevenberg",
      block_name.c_str(), linear_name.c_str(), fixed_json.c_str(), opt.vertices().size(),
      opt.edges().size(), initial_chi2, final_chi2, iterations, termination,
      std::chrono::duration<double>(t2 - t0).count(),
      std::chrono::duration<double>(t2 - t1).count(),
      std::chrono::duration<double>(t1 - t0).count(), load_seconds, usage.ru_maxrss / 1024.0);
  return 0;
}
