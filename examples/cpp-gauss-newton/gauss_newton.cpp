// A small Gauss-Newton for 2D pose graphs in C++ with Eigen, built as a WASI
// command module for mapbench's code suites (README, "Code submissions"):
// it reads one g2o problem on stdin and writes the posterior on stdout.
//
// It optimises VERTEX_SE2 poses under EDGE_SE2 constraints with g2o's residual
// (the one mapbench scores): e = t2v(Z^-1 (Xi^-1 Xj)), the angle wrapped. The
// first pose (or those on FIX lines) holds the gauge. Other vertices (2D
// landmarks, anything 3D) are written back as they came, and said so on
// stderr, which the server keeps as the run's log.
//
// No exceptions (WASI has none: build with -fno-exceptions), no threads, no files.

#include <Eigen/Sparse>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <vector>

namespace {

struct Pose {
    long id;
    double x, y, theta;
};

struct Edge {
    int i, j;
    double zx, zy, zt;
    Eigen::Matrix3d info;
};

double wrap(double a) {
    while (a > M_PI) a -= 2 * M_PI;
    while (a <= -M_PI) a += 2 * M_PI;
    return a;
}

// The error of an edge and its Jacobians with respect to the two poses.
Eigen::Vector3d error(const Pose& a, const Pose& b, const Edge& e, Eigen::Matrix3d* ja, Eigen::Matrix3d* jb) {
    const double ca = std::cos(a.theta), sa = std::sin(a.theta);
    const double cz = std::cos(e.zt), sz = std::sin(e.zt);
    Eigen::Matrix2d ra_t;  // Ra^T
    ra_t << ca, sa, -sa, ca;
    Eigen::Matrix2d rz_t;  // Rz^T
    rz_t << cz, sz, -sz, cz;
    Eigen::Matrix2d dra_t;  // d(Ra^T)/d(theta_a)
    dra_t << -sa, ca, -ca, -sa;
    const Eigen::Vector2d dt(b.x - a.x, b.y - a.y);
    const Eigen::Vector2d local = ra_t * dt;
    Eigen::Vector3d r;
    r.head<2>() = rz_t * (local - Eigen::Vector2d(e.zx, e.zy));
    r[2] = wrap(b.theta - a.theta - e.zt);
    if (ja != nullptr && jb != nullptr) {
        ja->setZero();
        jb->setZero();
        ja->block<2, 2>(0, 0) = -rz_t * ra_t;
        ja->block<2, 1>(0, 2) = rz_t * dra_t * dt;
        (*ja)(2, 2) = -1;
        jb->block<2, 2>(0, 0) = rz_t * ra_t;
        (*jb)(2, 2) = 1;
    }
    return r;
}

double chi2(const std::vector<Pose>& poses, const std::vector<Edge>& edges) {
    double total = 0;
    for (const Edge& e : edges) {
        const Eigen::Vector3d r = error(poses[e.i], poses[e.j], e, nullptr, nullptr);
        total += r.dot(e.info * r);
    }
    return total;
}

}  // namespace

int main() {
    std::vector<Pose> poses;
    std::vector<Edge> edges;
    std::vector<std::string> others;  // vertex lines written back as they are
    std::map<long, int> index;
    std::vector<long> fixed;
    std::vector<std::pair<long, long>> edge_ids;
    std::vector<Edge> raw;
    int skipped_edges = 0;
    static char line[1 << 16];
    while (std::fgets(line, sizeof line, stdin) != nullptr) {
        char tag[64];
        if (std::sscanf(line, "%63s", tag) != 1) continue;
        if (std::strcmp(tag, "VERTEX_SE2") == 0) {
            Pose p{};
            if (std::sscanf(line, "%*s %ld %lf %lf %lf", &p.id, &p.x, &p.y, &p.theta) == 4) {
                index[p.id] = static_cast<int>(poses.size());
                poses.push_back(p);
            }
        } else if (std::strcmp(tag, "EDGE_SE2") == 0) {
            long i = 0, j = 0;
            Edge e{};
            double u[6];
            if (std::sscanf(line, "%*s %ld %ld %lf %lf %lf %lf %lf %lf %lf %lf %lf", &i, &j, &e.zx, &e.zy, &e.zt, &u[0],
                            &u[1], &u[2], &u[3], &u[4], &u[5]) == 11) {
                e.info << u[0], u[1], u[2], u[1], u[3], u[4], u[2], u[4], u[5];
                edge_ids.emplace_back(i, j);
                raw.push_back(e);
            }
        } else if (std::strcmp(tag, "FIX") == 0) {
            long id = 0;
            if (std::sscanf(line, "%*s %ld", &id) == 1) fixed.push_back(id);
        } else if (std::strncmp(tag, "VERTEX", 6) == 0) {
            others.emplace_back(line);
        } else if (std::strncmp(tag, "EDGE", 4) == 0) {
            ++skipped_edges;
        }
    }
    for (size_t k = 0; k < raw.size(); ++k) {
        auto a = index.find(edge_ids[k].first), b = index.find(edge_ids[k].second);
        if (a == index.end() || b == index.end()) {
            ++skipped_edges;
            continue;
        }
        raw[k].i = a->second;
        raw[k].j = b->second;
        edges.push_back(raw[k]);
    }
    if (!others.empty() || skipped_edges > 0) {
        std::fprintf(stderr, "%zu vertices and %d edges are not SE2 poses and their edges: left as they came\n",
                     others.size(), skipped_edges);
    }
    const int n = static_cast<int>(poses.size());
    std::vector<bool> held(n, false);
    for (long id : fixed) {
        auto f = index.find(id);
        if (f != index.end()) held[f->second] = true;
    }
    if (fixed.empty() && n > 0) held[0] = true;

    double last = chi2(poses, edges);
    std::fprintf(stderr, "%d poses, %zu edges, chi2 %.9g\n", n, edges.size(), last);
    for (int iteration = 0; iteration < 20 && n > 0; ++iteration) {
        std::vector<Eigen::Triplet<double>> triplets;
        Eigen::VectorXd b = Eigen::VectorXd::Zero(3 * n);
        for (const Edge& e : edges) {
            Eigen::Matrix3d ja, jb;
            const Eigen::Vector3d r = error(poses[e.i], poses[e.j], e, &ja, &jb);
            const int blocks[2] = {e.i, e.j};
            const Eigen::Matrix3d* jac[2] = {&ja, &jb};
            for (int p = 0; p < 2; ++p) {
                b.segment<3>(3 * blocks[p]) += jac[p]->transpose() * e.info * r;
                for (int q = 0; q < 2; ++q) {
                    const Eigen::Matrix3d h = jac[p]->transpose() * e.info * *jac[q];
                    for (int u = 0; u < 3; ++u)
                        for (int v = 0; v < 3; ++v) triplets.emplace_back(3 * blocks[p] + u, 3 * blocks[q] + v, h(u, v));
                }
            }
        }
        // A held pose: its rows and columns are the identity, its step zero.
        for (int k = 0; k < n; ++k) {
            if (!held[k]) continue;
            for (int u = 0; u < 3; ++u) {
                triplets.emplace_back(3 * k + u, 3 * k + u, 1e12);
                b[3 * k + u] = 0;
            }
        }
        Eigen::SparseMatrix<double> h(3 * n, 3 * n);
        h.setFromTriplets(triplets.begin(), triplets.end());
        Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(h);
        if (solver.info() != Eigen::Success) {
            std::fprintf(stderr, "the normal equations are singular: stopping at iteration %d\n", iteration);
            break;
        }
        const Eigen::VectorXd step = solver.solve(-b);
        for (int k = 0; k < n; ++k) {
            if (held[k]) continue;
            poses[k].x += step[3 * k];
            poses[k].y += step[3 * k + 1];
            poses[k].theta = wrap(poses[k].theta + step[3 * k + 2]);
        }
        const double now = chi2(poses, edges);
        std::fprintf(stderr, "iteration %d: chi2 %.9g\n", iteration + 1, now);
        if (std::fabs(last - now) <= 1e-9 * last) break;
        last = now;
    }
    for (const Pose& p : poses) std::printf("VERTEX_SE2 %ld %.17g %.17g %.17g\n", p.id, p.x, p.y, p.theta);
    for (const std::string& l : others) std::fputs(l.c_str(), stdout);
    return 0;
}
