// Elastic joints of the compiled chain step: see ChainJoints.h. Each function names the NumPy
// function it follows; the loops keep NumPy's order of operations where it is cheap to, so the two
// engines agree to round-off (tests/test_chain_compiled.py).
#include "ChainJoints.h"
#include "ChainMath.h"
#include "openmm/OpenMMException.h"
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

using namespace OpenMM;

namespace FibrePlugin {
namespace chain {

namespace {

void refuse(const std::string& what) {
    throw OpenMMException("FibreChainIntegrator: " + what);
}

Vec3 unit(const Vec3& v, const char* what) {
    double n = std::sqrt(v.dot(v));
    if (n == 0)
        refuse(std::string("an elastic fibre has coincident beads (") + what + ")");
    return v / n;
}

// Left Jacobian of SO(3) (chain.shape._left_jacobians), with a series where its closed form
// loses its digits.
Mat3 leftJacobian(const Vec3& rho) {
    double t = std::sqrt(rho.dot(rho));
    double h = sinc(0.5 * t), a = 0.5 * h * h;
    double c = t < 1e-3 ? 1.0 / 6.0 - t * t / 120.0 + t * t * t * t / 5040.0 : (t - std::sin(t)) / (t * t * t);
    Mat3 k = skew(rho), k2 = multiply(k, k), out = identity();
    for (int i = 0; i < 9; i++)
        out[i] += a * k[i] + c * k2[i];
    return out;
}

// Unit connector directions from the anchored one (chain.shape._directions): outwards through
// the joints' rotations, normalised at the end as NumPy does.
void directions(const Vec3& dMid, const std::vector<Mat3>& rot, int nc, int anchor, Vec3* d) {
    d[anchor] = dMid;
    for (int k = anchor; k < nc - 1; k++)
        d[k + 1] = times(rot[k], d[k]);
    for (int k = anchor - 1; k >= 0; k--)
        d[k] = transposedTimes(rot[k], d[k + 1]);
    for (int k = 0; k < nc; k++)
        d[k] = d[k] / std::sqrt(d[k].dot(d[k]));
}

// Unit bisectors of every joint's two connectors (chain.joints._joint_axes).
void jointAxes(const Vec3* x, int ne, Vec3* t) {
    for (int j = 0; j < ne - 2; j++) {
        Vec3 a = x[j + 1] - x[j], b = x[j + 2] - x[j + 1];
        Vec3 s = a / std::sqrt(a.dot(a)) + b / std::sqrt(b.dot(b));
        double n = std::sqrt(s.dot(s));
        if (n < 1e-12)
            refuse("an elastic fibre folds back on itself at joint " + std::to_string(j));
        t[j] = s / n;
    }
}

// k_b (I - t t) + k_t t t, bending and torsion about the joint axis t.
Mat3 jointBlock(const Vec3& t, double kb, double kt) {
    Mat3 out;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double tt = t[i] * t[j];
            out[3 * i + j] = kb * ((i == j ? 1.0 : 0.0) - tt) + kt * tt;
        }
    return out;
}

// The right singular vectors (columns of v) and squared singular values of the NE x 3 matrix R
// by one-sided Jacobi: its columns are rotated pairwise until orthogonal, and their squared norms
// keep the small singular values' relative accuracy.
void rightSingular(std::vector<Vec3> R, Mat3& v, double s2[3]) {
    int ne = (int) R.size();
    v = identity();
    for (int sweep = 0; sweep < 60; sweep++) {
        bool rotated = false;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                double alpha = 0, beta = 0, gamma = 0;
                for (int b = 0; b < ne; b++) {
                    alpha += R[b][p] * R[b][p];
                    beta += R[b][q] * R[b][q];
                    gamma += R[b][p] * R[b][q];
                }
                if (gamma == 0 || std::abs(gamma) <= 1e-17 * std::sqrt(alpha * beta))
                    continue;
                rotated = true;
                double zeta = (beta - alpha) / (2 * gamma);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (std::abs(zeta) + std::sqrt(1 + zeta * zeta));
                double c = 1 / std::sqrt(1 + t * t), sn = c * t;
                for (int b = 0; b < ne; b++) {
                    double rp = R[b][p], rq = R[b][q];
                    R[b][p] = c * rp - sn * rq;
                    R[b][q] = sn * rp + c * rq;
                }
                for (int k = 0; k < 3; k++) {
                    double vp = v[3 * k + p], vq = v[3 * k + q];
                    v[3 * k + p] = c * vp - sn * vq;
                    v[3 * k + q] = sn * vp + c * vq;
                }
            }
        if (!rotated)
            break;
    }
    for (int k = 0; k < 3; k++) {
        s2[k] = 0;
        for (int b = 0; b < ne; b++)
            s2[k] += R[b][k] * R[b][k];
    }
}

// The loads less their rigid-body drag distribution (chain.joints._torque_free_loads): the
// pseudo-inverse of zeta I_g drops eigenvalues below 1e-12 of its largest (the spin of a straight
// chain about its own axis). I_g's eigenvalues are the sums of the other two squared singular
// values of R, so the spin's stays accurate for a nearly straight chain.
void torqueFreeLoads(const Vec3* x, const Vec3* F, int ne, double zeta, Vec3* out) {
    Vec3 centre, mean;
    for (int b = 0; b < ne; b++) {
        centre += x[b];
        mean += F[b];
    }
    centre = centre / ne;
    mean = mean / ne;
    std::vector<Vec3> R(ne);
    Vec3 torque;
    for (int b = 0; b < ne; b++) {
        R[b] = x[b] - centre;
        torque += R[b].cross(F[b]);
    }
    Mat3 vec;
    double s2[3];
    rightSingular(R, vec, s2);
    double values[3] = {zeta * (s2[1] + s2[2]), zeta * (s2[0] + s2[2]), zeta * (s2[0] + s2[1])};
    double largest = std::max(values[0], std::max(values[1], values[2]));
    Vec3 omega;
    for (int k = 0; k < 3; k++)
        if (values[k] > 1e-12 * largest) {
            Vec3 e(vec[k], vec[3 + k], vec[6 + k]);
            omega += e * (e.dot(torque) / values[k]);
        }
    for (int b = 0; b < ne; b++)
        out[b] = F[b] - mean - omega.cross(R[b]) * zeta;
}

// d x / d rho of the middle-anchored rebuild at fixed anchor direction and centroid
// (chain.shape._rebuild_jacobian): (3 NE) x (3 NJ), row-major.
void rebuildJacobian(const Vec3& dMid, const Vec3* rho, int ne, double b, std::vector<double>& jac) {
    int nj = ne - 2, nc = ne - 1, m = nj / 2;
    std::vector<Mat3> rot(nj), jl(nj), jlNeg(nj);
    for (int j = 0; j < nj; j++) {
        rot[j] = rotation(rho[j]);
        jl[j] = leftJacobian(rho[j]);
        jlNeg[j] = leftJacobian(-rho[j]);
    }
    std::vector<Vec3> d(nc);
    directions(dMid, rot, nc, m, d.data());
    Mat3 zero = {0, 0, 0, 0, 0, 0, 0, 0, 0};
    std::vector<Mat3> dd((size_t) nc * nj, zero);   // dd[k nj + j] = d(d_k) / d(rho_j)
    for (int k = m + 1; k < nc; k++) {               // far side: joints m .. k-1 move connector k
        for (int j = m; j < k - 1; j++)
            dd[k * nj + j] = multiply(rot[k - 1], dd[(k - 1) * nj + j]);
        Mat3 s = skew(d[k]);
        for (double& v : s)
            v = -v;
        dd[k * nj + k - 1] = multiply(s, jl[k - 1]);
    }
    for (int k = m - 1; k >= 0; k--) {               // base side: joints k .. m-1 move connector k
        Mat3 back = transpose(rot[k]);
        for (int j = k + 1; j < m; j++)
            dd[k * nj + j] = multiply(back, dd[(k + 1) * nj + j]);
        dd[k * nj + k] = multiply(skew(d[k]), jlNeg[k]);
    }
    // Beads: cumulative sums of b dd from bead 0, less their mean.
    std::vector<Mat3> dy((size_t) ne * nj, zero);
    for (int mu = 1; mu < ne; mu++)
        for (int j = 0; j < nj; j++)
            for (int e = 0; e < 9; e++)
                dy[mu * nj + j][e] = dy[(mu - 1) * nj + j][e] + b * dd[(mu - 1) * nj + j][e];
    for (int j = 0; j < nj; j++) {
        Mat3 mean = zero;
        for (int mu = 0; mu < ne; mu++)
            for (int e = 0; e < 9; e++)
                mean[e] += dy[mu * nj + j][e];
        for (int mu = 0; mu < ne; mu++)
            for (int e = 0; e < 9; e++)
                dy[mu * nj + j][e] -= mean[e] / ne;
    }
    int cols = 3 * nj;
    jac.assign((size_t) 3 * ne * cols, 0.0);
    for (int mu = 0; mu < ne; mu++)
        for (int j = 0; j < nj; j++)
            for (int i = 0; i < 3; i++)
                for (int l = 0; l < 3; l++)
                    jac[(size_t) (3 * mu + i) * cols + 3 * j + l] = dy[mu * nj + j][3 * i + l];
}

// The minimum-norm least-squares solution of the symmetric A x = b (cyclic Jacobi), dropping
// eigenvalues below 1e-12 of the largest in magnitude: for a symmetric matrix these are its
// singular values, so this is lstsq(A, b, rcond=1e-12).
void minimumNormSolve(std::vector<double> A, std::vector<double>& b, int n) {
    std::vector<double> V((size_t) n * n, 0.0);
    for (int i = 0; i < n; i++)
        V[(size_t) i * n + i] = 1.0;
    for (int sweep = 0; sweep < 100; sweep++) {
        double off = 0, diag = 0;
        for (int p = 0; p < n; p++) {
            diag += A[(size_t) p * n + p] * A[(size_t) p * n + p];
            for (int q = p + 1; q < n; q++)
                off += A[(size_t) p * n + q] * A[(size_t) p * n + q];
        }
        if (off == 0 || off <= 1e-32 * diag)
            break;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) {
                double apq = A[(size_t) p * n + q];
                if (apq == 0)
                    continue;
                double theta = (A[(size_t) q * n + q] - A[(size_t) p * n + p]) / (2 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1));
                double c = 1 / std::sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < n; k++) {
                    double akp = A[(size_t) k * n + p], akq = A[(size_t) k * n + q];
                    A[(size_t) k * n + p] = c * akp - s * akq;
                    A[(size_t) k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) {
                    double apk = A[(size_t) p * n + k], aqk = A[(size_t) q * n + k];
                    A[(size_t) p * n + k] = c * apk - s * aqk;
                    A[(size_t) q * n + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < n; k++) {
                    double vkp = V[(size_t) k * n + p], vkq = V[(size_t) k * n + q];
                    V[(size_t) k * n + p] = c * vkp - s * vkq;
                    V[(size_t) k * n + q] = s * vkp + c * vkq;
                }
            }
    }
    double largest = 0;
    for (int k = 0; k < n; k++)
        largest = std::max(largest, std::abs(A[(size_t) k * n + k]));
    std::vector<double> x(n, 0.0);
    for (int k = 0; k < n; k++) {
        double value = A[(size_t) k * n + k];
        if (!(std::abs(value) > 1e-12 * largest))
            continue;
        double proj = 0;
        for (int i = 0; i < n; i++)
            proj += V[(size_t) i * n + k] * b[i];
        proj /= value;
        for (int i = 0; i < n; i++)
            x[i] += V[(size_t) i * n + k] * proj;
    }
    b = x;
}

} // namespace

void chainFromRotations(const Vec3& dMid, const Vec3* rho, int ne, double b, const Vec3& com, Vec3* out) {
    int nc = ne - 1;
    std::vector<Mat3> rot(std::max(ne - 2, 0));
    for (int j = 0; j < ne - 2; j++)
        rot[j] = rotation(rho[j]);
    std::vector<Vec3> d(nc);
    directions(unit(dMid, "middle connector"), rot, nc, (ne - 2) / 2, d.data());
    out[0] = Vec3();
    for (int k = 0; k < nc; k++)
        out[k + 1] = out[k] + d[k] * b;
    Vec3 mean;
    for (int mu = 0; mu < ne; mu++)
        mean += out[mu];
    mean = mean / ne;
    for (int mu = 0; mu < ne; mu++)
        out[mu] = out[mu] - mean + com;
}

void quasiStaticRotations(const Vec3* x, const Vec3* F, int ne, double kb, double kt, Vec3* rho) {
    std::vector<Vec3> t(ne - 2);
    jointAxes(x, ne, t.data());
    for (int j = 0; j < ne - 2; j++) {
        Vec3 left, right;   // eq. 3.12 split at the joint bead j+1 (A6)
        for (int mu = 0; mu < ne; mu++) {
            if (mu < j + 1)
                left += (x[mu] - x[j + 1]).cross(F[mu]);
            else if (mu > j + 1)
                right += (x[mu] - x[j + 1]).cross(F[mu]);
        }
        // The lesser of two opposing moments flexes the joint; aligned ones do not (3.21, A7).
        Vec3 y;
        if (left.dot(right) < 0)
            y = left.dot(left) <= right.dot(right) ? left : -right;
        Vec3 yt = t[j] * y.dot(t[j]);
        rho[j] = -(y - yt) / kb - yt / kt;
    }
}

void implicitJointStep(const Vec3* x, Vec3* rho, const Vec3* F, int ne, double kb, double kt, double zeta, double dt) {
    int nj = ne - 2, n = 3 * nj, m = nj / 2;
    double b = 0;
    for (int k = 0; k < ne - 1; k++) {
        Vec3 q = x[k + 1] - x[k];
        b += std::sqrt(q.dot(q));
    }
    b /= ne - 1;
    Vec3 dMid = unit(x[m + 1] - x[m], "middle connector");
    std::vector<double> jac;
    rebuildJacobian(dMid, rho, ne, b, jac);
    std::vector<Vec3> t(nj), loads(ne);
    jointAxes(x, ne, t.data());
    torqueFreeLoads(x, F, ne, zeta, loads.data());
    std::vector<double> lhs((size_t) n * n, 0.0), rhs(n, 0.0);
    double frobenius = 0;
    for (int r = 0; r < 3 * ne; r++) {
        const double* row = &jac[(size_t) r * n];
        double f = loads[r / 3][r % 3];
        for (int i = 0; i < n; i++) {
            frobenius += row[i] * row[i];
            rhs[i] += row[i] * f;
            for (int k = 0; k < n; k++)
                lhs[(size_t) i * n + k] += row[i] * row[k];
        }
    }
    for (double& v : lhs)
        v *= zeta / dt;
    for (int j = 0; j < nj; j++) {
        Mat3 block = jointBlock(t[j], kb, kt);
        Vec3 restoring = times(block, rho[j]);
        for (int a = 0; a < 3; a++) {
            rhs[3 * j + a] -= restoring[a];
            for (int c = 0; c < 3; c++)
                lhs[(size_t) (3 * j + a) * n + 3 * j + c] += block[3 * a + c];
        }
    }
    // The smallest eigenvalue is >= min(k_b, k_t) and the largest <= max(k_b, k_t) + (zeta/dt)
    // |J|_F^2: below a condition number of 1e3 Cholesky is exact; softer fibres take the
    // minimum-norm solve (chain.joints._implicit_joint_step).
    double bound = std::max(kb, kt) + (zeta / dt) * frobenius;
    std::vector<double> step = rhs, factor = lhs;
    if (!(1e3 * std::min(kb, kt) > bound && cholesky(factor, step, n))) {
        step = rhs;
        minimumNormSolve(lhs, step, n);
    }
    for (int j = 0; j < nj; j++)
        rho[j] += Vec3(step[3 * j], step[3 * j + 1], step[3 * j + 2]);
}

void rotationBetween(const Vec3& a, const Vec3& b, double out[9]) {
    Vec3 axis = a.cross(b);
    double s = std::sqrt(axis.dot(axis)), c = a.dot(b);
    Mat3 r = s < 1e-15 ? identity() : rotation(axis / s * std::atan2(s, c));
    std::copy(r.begin(), r.end(), out);
}

} // namespace chain
} // namespace FibrePlugin
