// Reference (and CPU) platform kernel for FibreLubricationForce: OpenMM's voxel-hash neighbour
// list over centre distances up to 2 max(a) + cutoff gap, then the squeeze force on each pair.
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/reference/ReferenceForce.h"
#include "openmm/KernelFactory.h"
#include "openmm/internal/windowsExport.h"
#include <algorithm>
#include <cmath>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

// ReferenceFibreStokesKernel.cpp
KernelImpl* createReferenceFibreStokesKernel(std::string name, const Platform& platform);
// ReferenceFibreChainKernel.cpp
KernelImpl* createReferenceFibreChainKernel(std::string name, const Platform& platform);

namespace {

class ReferenceCalcFibreLubricationForceKernel : public CalcFibreLubricationForceKernel {
public:
    ReferenceCalcFibreLubricationForceKernel(std::string name, const Platform& platform)
        : CalcFibreLubricationForceKernel(name, platform) {}
    void initialize(const System& system, const FibreLubricationForce& force) override {
        int n = force.getNumParticles();
        bodies.resize(n);
        radii.resize(n);
        for (int i = 0; i < n; i++)
            force.getParticleParameters(i, bodies[i], radii[i]);
        prefactor = 3 * M_PI * force.getViscosity();
        cutoffGap = force.getCutoffGap();
        shift = force.getShifted() ? 1 / cutoffGap : 0.0;
        contactGap = force.getContactGap();
        maxDistance = force.getMaxInteractionDistance();
        periodic = force.usesPeriodicBoundaryConditions();
        gradient = force.getFlowGradient();
        useGradient = force.usesFlowGradient();
        solve = force.getSolve();
        tolerance = force.getSolverTolerance();
        maxIterations = force.getSolverMaxIterations();
        zeta.resize(n);
        for (int i = 0; i < n; i++)
            zeta[i] = 6 * M_PI * force.getViscosity() * radii[i];
        if (periodic) {
            Vec3 a, b, c;
            system.getDefaultPeriodicBoxVectors(a, b, c);
            double minEdge = std::min(a[0], std::min(b[1], c[2]));
            if (maxDistance > 0.5 * minEdge)
                throw OpenMMException("FibreLubricationForce: the interaction distance exceeds half the periodic box");
        }
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& x = *data->positions;
        const std::vector<Vec3>& v = *data->velocities;
        std::vector<Vec3>& f = *data->forces;
        double rate = useGradient ? context.getParameter(FibreLubricationForce::FlowRate()) : 0.0;
        // The lattice at the time elapsed since the box was set: each vector carried by the flow,
        // k' = k + tau rate G k (the Lees-Edwards image layers move with the flow within a step).
        double elapsed = context.getParameter(FibreLubricationForce::Elapsed());
        Vec3 box[3];
        for (int k = 0; k < 3; k++) {
            const Vec3& e = data->periodicBoxVectors[k];
            box[k] = e;
            if (periodic && useGradient && elapsed != 0)
                box[k] += flowOf(e) * (elapsed * rate);
        }
        double horizon = context.getParameter(FibreLubricationForce::CrossingHorizon());
        if (horizon != 0)
            return includeEnergy ? crossingTime(x, v, box, rate, horizon) : 0.0;
        if (!includeForces)
            return 0.0;
        // Between position updates (the integrator's CG evaluates this force many times at fixed
        // positions) the interacting pairs, their resistances and flow terms are reused.
        bool moved = (x.size() != cachedPositions.size());
        for (size_t i = 0; !moved && i < x.size(); i++)
            moved = (x[i] != cachedPositions[i]);
        for (int k = 0; !moved && periodic && k < 3; k++)
            moved = (box[k] != cachedBox[k]);
        if (moved) {
            // A Verlet list: the candidates within maxDistance + skin, kept while no pair can have
            // come within maxDistance unseen (listStillValid).
            double now = context.getTime() + elapsed;
            if (!listStillValid(x, box, rate, now)) {
                findPairs(x, box, maxDistance + skin, pairs);
                listPositions = x;
                listRate = rate;
                listTime = now;
                for (int k = 0; k < 3; k++)
                    listBox[k] = box[k];
                statistics[5] += 1;
            }
            cachedPositions = x;
            if (periodic)
                for (int k = 0; k < 3; k++)
                    cachedBox[k] = box[k];
        }
        if (moved || rate != cachedRate)
            findActivePairs(x, box, rate);
        if (solve)
            solveVelocities(context, v, f);
        else
            for (const Pair& q : active) {
                double s = q.c * (q.u.dot(v[q.i] - v[q.j]) - q.affine);
                f[q.i] -= q.u * s;
                f[q.j] += q.u * s;
            }
        return 0.0;
    }
    double getSolverStatistic(int k) const override {
        return statistics[k];
    }
private:
    // Whether the pair list built at listPositions still holds every pair within maxDistance: each
    // subunit's displacement from the affine motion of the imposed flow since then (the flow's
    // strain there, rate (t - t0), from the Context time and the elapsed parameter) is delta_i,
    // and a pair vector d (any image) changes by delta_j - delta_i + strain K d, so the list holds
    // while 2 max |delta| + |strain| |K| (maxDistance + skin) <= skin. In a Lees-Edwards box the
    // image lattice moves with the same affine map (its tilt may jump by a whole edge: the same
    // lattice). A changed rate or other box edges rebuild it.
    bool listStillValid(const std::vector<Vec3>& x, const Vec3* box, double rate, double now) const {
        if (listPositions.size() != x.size() || rate != listRate)
            return false;
        for (int k = 0; periodic && k < 3; k++)
            if (box[k][k] != listBox[k][k] || (k != 1 && box[k] != listBox[k]))
                return false;
        double strain = useGradient ? rate * (now - listTime) : 0.0;
        double knorm = 0;
        if (useGradient)
            for (double g : gradient)
                knorm += g * g;
        double budget = skin - std::abs(strain) * std::sqrt(knorm) * (maxDistance + skin);
        if (budget <= 0)
            return false;
        double limit2 = 0.25 * budget * budget, worst = 0;
        for (size_t i = 0; i < x.size(); i++) {
            Vec3 delta = x[i] - listPositions[i];
            if (strain != 0)
                delta -= flowOf(listPositions[i]) * strain;
            worst = std::max(worst, delta.dot(delta));
            if (worst > limit2)
                return false;
        }
        return true;
    }
    // K d, the unit flow gradient applied to a displacement.
    Vec3 flowOf(const Vec3& d) const {
        return Vec3(gradient[0] * d[0] + gradient[1] * d[1] + gradient[2] * d[2],
                    gradient[3] * d[0] + gradient[4] * d[1] + gradient[5] * d[2],
                    gradient[6] * d[0] + gradient[7] * d[1] + gradient[8] * d[2]);
    }
    struct Pair {
        int i, j;
        double c, affine;   // resistance; u . (rate G d), the imposed flow's squeeze velocity
        Vec3 u;
    };
    // The interacting pairs: F_i = -c u (u . (v_i - v_j')), u = (r_j - r_i) / r, and v_j' the
    // velocity of the image of j at r_i + d when the velocities are relative to the flow (see
    // the force's header): v_i - v_j' = v_i - v_j - rate G d.
    void findActivePairs(const std::vector<Vec3>& x, const Vec3* box, double rate) {
        cachedRate = rate;
        active.clear();
        double delta[ReferenceForce::LastDeltaRIndex];
        for (const std::pair<int, int>& p : pairs) {
            int i = p.first, j = p.second;
            if (bodies[i] == bodies[j])
                continue;
            if (periodic)
                ReferenceForce::getDeltaRPeriodic(x[i], x[j], box, delta);
            else
                ReferenceForce::getDeltaR(x[i], x[j], delta);
            double r = delta[ReferenceForce::RIndex];
            double gap = r - radii[i] - radii[j];
            if (gap > cutoffGap)
                continue;
            double a = 2 * radii[i] * radii[j] / (radii[i] + radii[j]);
            Pair q;
            q.i = i;
            q.j = j;
            q.c = prefactor * a * a * (1 / std::max(gap, contactGap) - shift);
            Vec3 d(delta[ReferenceForce::XIndex], delta[ReferenceForce::YIndex], delta[ReferenceForce::ZIndex]); // r_j - r_i
            q.u = d / r;
            q.affine = 0;
            if (useGradient) {
                q.affine = rate * q.u.dot(flowOf(d));
            }
            active.push_back(q);
        }
    }
    // Candidate pairs (i < j) of different bodies with centres closer than maxDistance (the
    // minimum image in a periodic, possibly triclinic, box in OpenMM's reduced form): a cell list
    // in fractional coordinates, n_k cells along box vector k with n_k = floor(w_k / maxDistance),
    // w_k the box's width across the faces spanned by the other two vectors, so that the
    // neighbouring cells (+-1 along each vector) hold every partner. (OpenMM's voxel-hash list,
    // used before, took about 3 ms per call for 736 subunits in a development measurement.)
    void findPairs(const std::vector<Vec3>& x, const Vec3* box, double reach, std::vector<std::pair<int, int> >& pairs) const {
        int n = (int) x.size();
        pairs.clear();
        double maxDistance = reach;
        double cutoff2 = reach * reach;
        std::vector<Vec3> frac(n);
        int cells[3];
        if (periodic) {
            const Vec3 &a = box[0], &b = box[1], &c = box[2];
            double volume = a[0] * b[1] * c[2];
            Vec3 bc = b.cross(c), ca = c.cross(a), ab = a.cross(b);
            double width[3] = {volume / std::sqrt(bc.dot(bc)), volume / std::sqrt(ca.dot(ca)), volume / std::sqrt(ab.dot(ab))};
            for (int k = 0; k < 3; k++)
                cells[k] = std::max(1, (int) std::floor(width[k] / maxDistance));
            for (int i = 0; i < n; i++) {
                double sc = x[i][2] / c[2];
                double sb = (x[i][1] - sc * c[1]) / b[1];
                double sa = (x[i][0] - sb * b[0] - sc * c[0]) / a[0];
                frac[i] = Vec3(sa - std::floor(sa), sb - std::floor(sb), sc - std::floor(sc));
            }
        }
        else {
            Vec3 lo = x[0], hi = x[0];
            for (int i = 1; i < n; i++)
                for (int k = 0; k < 3; k++) {
                    lo[k] = std::min(lo[k], x[i][k]);
                    hi[k] = std::max(hi[k], x[i][k]);
                }
            for (int k = 0; k < 3; k++)
                cells[k] = std::max(1, (int) std::min(1e6, std::floor((hi[k] - lo[k]) / maxDistance)));
            for (int i = 0; i < n; i++)
                for (int k = 0; k < 3; k++)
                    frac[i][k] = hi[k] > lo[k] ? (x[i][k] - lo[k]) / (hi[k] - lo[k]) * (1 - 1e-12) : 0.0;
        }
        // Fewer, larger cells stay correct: keep the grid to about eight cells per subunit.
        int cap = std::max(1, (int) std::cbrt(8.0 * n) + 1);
        for (int k = 0; k < 3; k++)
            cells[k] = std::min(cells[k], cap);
        int total = cells[0] * cells[1] * cells[2];
        std::vector<int> cellOf(n), cellStart(total + 1, 0), cellAtoms(n);
        for (int i = 0; i < n; i++) {
            int id[3];
            for (int k = 0; k < 3; k++)
                id[k] = std::max(0, std::min(cells[k] - 1, (int) (frac[i][k] * cells[k])));
            cellOf[i] = (id[0] * cells[1] + id[1]) * cells[2] + id[2];
            cellStart[cellOf[i] + 1]++;
        }
        for (int k = 0; k < total; k++)
            cellStart[k + 1] += cellStart[k];
        std::vector<int> fill(cellStart.begin(), cellStart.end() - 1);
        for (int i = 0; i < n; i++)
            cellAtoms[fill[cellOf[i]]++] = i;
        // The distinct neighbouring cells along each vector: with one or two cells (periodic) the
        // offsets -1, 0, +1 fall on the same cells.
        std::vector<int> offsets[3];
        for (int k = 0; k < 3; k++) {
            if (periodic && cells[k] == 1)
                offsets[k] = {0};
            else if (periodic && cells[k] == 2)
                offsets[k] = {0, 1};
            else
                offsets[k] = {-1, 0, 1};
        }
        double delta[ReferenceForce::LastDeltaRIndex];
        for (int i = 0; i < n; i++) {
            int c0 = cellOf[i] / (cells[1] * cells[2]), c1 = (cellOf[i] / cells[2]) % cells[1], c2 = cellOf[i] % cells[2];
            for (int d0 : offsets[0])
                for (int d1 : offsets[1])
                    for (int d2 : offsets[2]) {
                        int e[3] = {c0 + d0, c1 + d1, c2 + d2};
                        bool outside = false;
                        for (int k = 0; k < 3; k++) {
                            if (periodic)
                                e[k] = (e[k] + cells[k]) % cells[k];
                            else if (e[k] < 0 || e[k] >= cells[k])
                                outside = true;
                        }
                        if (outside)
                            continue;
                        int cell = (e[0] * cells[1] + e[1]) * cells[2] + e[2];
                        for (int q = cellStart[cell]; q < cellStart[cell + 1]; q++) {
                            int j = cellAtoms[q];
                            if (j <= i || bodies[i] == bodies[j])
                                continue;
                            if (periodic)
                                ReferenceForce::getDeltaRPeriodic(x[i], x[j], box, delta);
                            else
                                ReferenceForce::getDeltaR(x[i], x[j], delta);
                            if (delta[ReferenceForce::R2Index] <= cutoff2)
                                pairs.emplace_back(i, j);
                        }
                    }
        }
    }
    // The crossing mode of the force's header: the earliest s in (0, H] at which a pair's gap
    // reaches the cutoff along d(s) = d + s d', d = r_j' - r_i, d' = v_j - v_i (+ rate G d with a
    // gradient), i.e. |d(s)| = R = a_i + a_j + cutoff gap; H if no pair does. The candidates are
    // the pairs that can come within R in time H: |d| (1 - H |rate G|) <= R + 2 H max|v|.
    double crossingTime(const std::vector<Vec3>& x, const std::vector<Vec3>& v, const Vec3* box, double rate,
                        double horizon) const {
        if (!(horizon > 0))
            throw OpenMMException("FibreLubricationForce: the crossing horizon must be positive");
        double vmax = 0, gnorm = 0;
        for (const Vec3& vi : v)
            vmax = std::max(vmax, std::sqrt(vi.dot(vi)));
        if (useGradient) {
            for (double g : gradient)
                gnorm += g * g;
            gnorm = std::abs(rate) * std::sqrt(gnorm);
        }
        if (horizon * gnorm >= 0.5)
            throw OpenMMException("FibreLubricationForce: the crossing horizon exceeds half a strain unit");
        double reach = (maxDistance + 2 * horizon * vmax) / (1 - horizon * gnorm);
        if (periodic) {
            // The nearest image is unique within 0.4 of the smallest edge in a sheared box: beyond
            // that, look only as far ahead as pairs that close can reach the cutoff.
            // (0.4: cell.MAX_REACH_FRACTION on the Python side)
            double limit = 0.4 * std::min(box[0][0], std::min(box[1][1], box[2][2]));
            if (reach > limit) {
                horizon = std::max(0.0, (limit - maxDistance) / (2 * vmax + gnorm * limit));
                reach = limit;
            }
        }
        std::vector<std::pair<int, int> > candidates;
        findPairs(x, box, reach, candidates);
        double earliest = horizon;
        double delta[ReferenceForce::LastDeltaRIndex];
        for (const std::pair<int, int>& p : candidates) {
            int i = p.first, j = p.second;
            if (periodic)
                ReferenceForce::getDeltaRPeriodic(x[i], x[j], box, delta);
            else
                ReferenceForce::getDeltaR(x[i], x[j], delta);
            Vec3 d(delta[ReferenceForce::XIndex], delta[ReferenceForce::YIndex], delta[ReferenceForce::ZIndex]);
            Vec3 dd = v[j] - v[i];
            if (useGradient)
                dd += flowOf(d) * rate;
            double R = radii[i] + radii[j] + cutoffGap;
            double A = dd.dot(dd), B = d.dot(dd), C = d.dot(d) - R * R;
            double disc = B * B - A * C;
            if (!(A > 0) || disc < 0)
                continue;
            double root = std::sqrt(disc), s;
            if (C > 0) {                         // outside: the entering root, if approaching
                if (B >= 0)
                    continue;
                s = C / (root - B);
            }
            else                                 // inside (or on the cutoff): the leaving root
                s = B > 0 ? -C / (B + root) : (root - B) / A;
            // (a pair exactly on the cutoff and leaving gives s = 0: it leaves at once, ignored)
            if (s > 0 && s < earliest)
                earliest = s;
        }
        return earliest;
    }
    // y = (D + L) w
    void multiply(const std::vector<Vec3>& w, std::vector<Vec3>& y) const {
        for (size_t i = 0; i < w.size(); i++)
            y[i] = w[i] * diagonal[i];
        for (const Pair& q : active) {
            Vec3 t = q.u * (q.c * q.u.dot(w[q.i] - w[q.j]));
            y[q.i] += t;
            y[q.j] -= t;
        }
    }
    // The solve mode of the force's header: b = v, F = D (w - b) added to f.
    void solveVelocities(ContextImpl& context, const std::vector<Vec3>& b, std::vector<Vec3>& f) {
        int n = (int) b.size();
        double alpha = context.getParameter(FibreLubricationForce::Weight());
        if (!(alpha > 0 && alpha <= 1))
            throw OpenMMException("FibreLubricationForce: the weight parameter must be in (0, 1]");
        statistics[0] += 1;
        if (active.empty())
            return;
        diagonal.resize(n);
        for (int i = 0; i < n; i++)
            diagonal[i] = zeta[i] / alpha;
        // right-hand side D b + g, g_i = sum c u (u . rate G d) (= -g_j)
        rhs.resize(n);
        for (int i = 0; i < n; i++)
            rhs[i] = b[i] * diagonal[i];
        for (const Pair& q : active) {
            rhs[q.i] += q.u * (q.c * q.affine);
            rhs[q.j] -= q.u * (q.c * q.affine);
        }
        // conjugate gradients from w = b
        w = b;
        res.resize(n);
        p.resize(n);
        ap.resize(n);
        multiply(w, ap);
        double bb = 0, rr = 0;
        for (int i = 0; i < n; i++) {
            res[i] = rhs[i] - ap[i];
            bb += rhs[i].dot(rhs[i]);
            rr += res[i].dot(res[i]);
        }
        p = res;
        double limit = tolerance * tolerance * bb;
        int iterations = 0;
        while (rr > limit && iterations < maxIterations) {
            multiply(p, ap);
            double pap = 0;
            for (int i = 0; i < n; i++)
                pap += p[i].dot(ap[i]);
            if (!(pap > 0))
                break;
            double step = rr / pap, rrNew = 0;
            for (int i = 0; i < n; i++) {
                w[i] += p[i] * step;
                res[i] -= ap[i] * step;
                rrNew += res[i].dot(res[i]);
            }
            for (int i = 0; i < n; i++)
                p[i] = res[i] + p[i] * (rrNew / rr);
            rr = rrNew;
            iterations++;
        }
        statistics[1] += iterations;
        statistics[2] = std::max(statistics[2], (double) iterations);
        if (rr > limit)
            statistics[3] += 1;
        statistics[4] = std::max(statistics[4], bb > 0 ? std::sqrt(rr / bb) : 0.0);
        for (int i = 0; i < n; i++)
            f[i] += (w[i] - b[i]) * diagonal[i];
    }
    std::vector<Pair> active;
    double cachedRate = 0.0;
    std::vector<double> zeta, diagonal;
    std::vector<Vec3> rhs, w, res, p, ap;
    double statistics[6] = {0, 0, 0, 0, 0, 0};
    bool solve;
    double tolerance;
    int maxIterations;
    std::vector<int> bodies;
    std::vector<double> radii, gradient;
    bool useGradient;
    std::vector<std::pair<int, int> > pairs;
    std::vector<Vec3> cachedPositions, listPositions;
    Vec3 cachedBox[3], listBox[3];
    double listRate = 0, listTime = 0;
    // The Verlet list's skin, in radii: wider lists are rebuilt less often but filtered longer.
    double skin = 0.3;
    double prefactor, cutoffGap, contactGap, maxDistance, shift;
    bool periodic;
};

class ReferenceCalcFibreWakeForceKernel : public CalcFibreWakeForceKernel {
public:
    ReferenceCalcFibreWakeForceKernel(std::string name, const Platform& platform) : CalcFibreWakeForceKernel(name, platform) {}
    void initialize(const System& system, const FibreWakeForce& force) override {
        int n = force.getNumParticles();
        bodies.resize(n);
        zeta.resize(n);
        for (int i = 0; i < n; i++) {
            double radius;
            force.getParticleParameters(i, bodies[i], radius);
            zeta[i] = 6 * M_PI * force.getViscosity() * radius;
        }
        oseen = 1.0 / (8 * M_PI * force.getViscosity());
        periodic = force.usesPeriodicBoundaryConditions();
        layers = periodic ? force.getLayers() : 0;
        exclude = force.getExcludeSameBody();
        window2 = force.getWindow() > 0 ? force.getWindow() * force.getWindow() : HUGE_VAL;
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        if (!includeForces)
            return 0.0;
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& x = *data->positions;
        const std::vector<Vec3>& q = *data->velocities;          // the point-force strengths
        std::vector<Vec3>& f = *data->forces;
        const Vec3* box = data->periodicBoxVectors;
        int n = (int) x.size();
        for (int i = 0; i < n; i++) {
            Vec3 v;
            for (int j = 0; j < n; j++) {
                Vec3 d0 = x[i] - x[j];
                if (periodic) {
                    // the copy of j nearest to i, then the (2L + 1)^3 lattice around it
                    d0 -= box[2] * std::round(d0[2] / box[2][2]);
                    d0 -= box[1] * std::round(d0[1] / box[1][1]);
                    d0 -= box[0] * std::round(d0[0] / box[0][0]);
                }
                for (int a = -layers; a <= layers; a++)
                    for (int b = -layers; b <= layers; b++)
                        for (int c = -layers; c <= layers; c++) {
                            bool primary = (a == 0 && b == 0 && c == 0);
                            if (primary && (i == j || (exclude && bodies[i] == bodies[j])))
                                continue;
                            Vec3 d = d0 + box[0] * a + box[1] * b + box[2] * c;
                            double r2 = d.dot(d);
                            if (r2 == 0 || r2 > window2)
                                continue;
                            double r = std::sqrt(r2);
                            v += (q[j] + d * (d.dot(q[j]) / r2)) * (oseen / r);
                        }
            }
            f[i] += v * zeta[i];
        }
        return 0.0;
    }
private:
    std::vector<int> bodies;
    std::vector<double> zeta;
    double oseen, window2;
    bool periodic, exclude;
    int layers;
};

class ReferenceFibreKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        if (name == CalcFibreLubricationForceKernel::Name())
            return new ReferenceCalcFibreLubricationForceKernel(name, platform);
        if (name == CalcFibreWakeForceKernel::Name())
            return new ReferenceCalcFibreWakeForceKernel(name, platform);
        if (name == IntegrateFibreStokesStepKernel::Name())
            return createReferenceFibreStokesKernel(name, platform);
        if (name == IntegrateFibreChainStepKernel::Name())
            return createReferenceFibreChainKernel(name, platform);
        throw OpenMMException("openmm-fibre: unknown kernel " + name);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    for (const char* name : {"Reference", "CPU"}) {
        try {
            Platform& platform = Platform::getPlatformByName(name);
            platform.registerKernelFactory(CalcFibreLubricationForceKernel::Name(), new ReferenceFibreKernelFactory());
            platform.registerKernelFactory(CalcFibreWakeForceKernel::Name(), new ReferenceFibreKernelFactory());
            platform.registerKernelFactory(IntegrateFibreStokesStepKernel::Name(), new ReferenceFibreKernelFactory());
            platform.registerKernelFactory(IntegrateFibreChainStepKernel::Name(), new ReferenceFibreKernelFactory());
        }
        catch (std::exception&) {
            // That platform is not present.
        }
    }
}
