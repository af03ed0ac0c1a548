// Small dense helpers of the chain method's compiled step: 3 x 3 matrices (row-major), Rodrigues'
// rotation and the symmetric 3 x 3 eigenproblem, shared by the step (ReferenceFibreChainKernel.cpp)
// and the joints (ChainJoints.cpp). Each follows the NumPy function named beside it, so that the
// two engines agree to round-off.
#ifndef FIBRE_CHAIN_MATH_H_
#define FIBRE_CHAIN_MATH_H_

#include "openmm/Vec3.h"
#include <array>
#include <cmath>
#include <vector>

namespace FibrePlugin {
namespace chain {

using OpenMM::Vec3;

typedef std::array<double, 9> Mat3;   // row-major

inline Vec3 times(const Mat3& m, const Vec3& v) {
    return Vec3(m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
                m[6] * v[0] + m[7] * v[1] + m[8] * v[2]);
}

inline Vec3 transposedTimes(const Mat3& m, const Vec3& v) {
    return Vec3(m[0] * v[0] + m[3] * v[1] + m[6] * v[2], m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
                m[2] * v[0] + m[5] * v[1] + m[8] * v[2]);
}

inline Mat3 multiply(const Mat3& a, const Mat3& b) {
    Mat3 c;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    return c;
}

inline Mat3 identity() {
    return {1, 0, 0, 0, 1, 0, 0, 0, 1};
}

inline double sinc(double t) {   // sin(t) / t through NumPy's sinc(t / pi)
    if (t == 0)
        return 1.0;
    double y = M_PI * (t / M_PI);
    return std::sin(y) / y;
}

// Rodrigues' formula (chain.shape.rotation_matrices).
inline Mat3 rotation(const Vec3& rho) {
    double t = std::sqrt(rho.dot(rho));
    double s = sinc(t), h = sinc(0.5 * t), c = 0.5 * h * h;
    Mat3 k = {0, -rho[2], rho[1], rho[2], 0, -rho[0], -rho[1], rho[0], 0};
    Mat3 k2 = multiply(k, k), out = identity();
    for (int i = 0; i < 9; i++)
        out[i] += s * k[i] + c * k2[i];
    return out;
}

// Eigen-decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations: values, and vectors
// as the columns of vec.
inline void symmetricEigen(Mat3 a, double values[3], Mat3& vec) {
    vec = identity();
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = a[1] * a[1] + a[2] * a[2] + a[5] * a[5];
        double scale = a[0] * a[0] + a[4] * a[4] + a[8] * a[8];
        if (off <= 1e-34 * scale || off == 0)
            break;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                double apq = a[3 * p + q];
                if (apq == 0)
                    continue;
                double theta = (a[3 * q + q] - a[3 * p + p]) / (2 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1));
                double c = 1 / std::sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < 3; k++) {   // a <- a J
                    double akp = a[3 * k + p], akq = a[3 * k + q];
                    a[3 * k + p] = c * akp - s * akq;
                    a[3 * k + q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; k++) {   // a <- J^T a
                    double apk = a[3 * p + k], aqk = a[3 * q + k];
                    a[3 * p + k] = c * apk - s * aqk;
                    a[3 * q + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; k++) {
                    double vkp = vec[3 * k + p], vkq = vec[3 * k + q];
                    vec[3 * k + p] = c * vkp - s * vkq;
                    vec[3 * k + q] = s * vkp + c * vkq;
                }
            }
    }
    for (int k = 0; k < 3; k++)
        values[k] = a[4 * k];
}

inline Mat3 transpose(const Mat3& m) {
    return {m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]};
}

// [v]_x, the cross-product matrix (chain.shape._skew).
inline Mat3 skew(const Vec3& v) {
    return {0, -v[2], v[1], v[2], 0, -v[0], -v[1], v[0], 0};
}

// A x = b for symmetric positive definite A (n x n, row-major), factorised in place and x written
// over b; false (A and b then partly overwritten) if A is not positive definite.
inline bool cholesky(std::vector<double>& A, std::vector<double>& b, int n) {
    for (int j = 0; j < n; j++) {
        double* rj = &A[(size_t) j * n];
        double d = rj[j];
        for (int k = 0; k < j; k++)
            d -= rj[k] * rj[k];
        if (!(d > 0))
            return false;
        d = std::sqrt(d);
        rj[j] = d;
        for (int i = j + 1; i < n; i++) {
            double* ri = &A[(size_t) i * n];
            double s = ri[j];
            for (int k = 0; k < j; k++)
                s -= ri[k] * rj[k];
            ri[j] = s / d;
        }
    }
    for (int i = 0; i < n; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++)
            s -= A[(size_t) i * n + k] * b[k];
        b[i] = s / A[(size_t) i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < n; k++)
            s -= A[(size_t) k * n + i] * b[k];
        b[i] = s / A[(size_t) i * n + i];
    }
    return true;
}

} // namespace chain
} // namespace FibrePlugin

#endif
