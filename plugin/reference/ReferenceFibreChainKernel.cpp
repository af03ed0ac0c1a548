// Reference (and CPU) kernel of FibreChainIntegrator: the chain method's fibre-level step, a line-
// for-line port of openmm_fibre/chain/engine.py (ChainEngine._step), chain/hydro.py (the wake,
// lubrication, the contact rule), chain/resistance.py (the implicit deviation, the hard core) and
// chain/kinematics.py (Jeffery's rate, eq. 3.31). Rounding to the nearest image follows NumPy
// (half to even), and every pair loop visits pairs in the NumPy engine's order (i < j), so that
// the two engines agree to round-off.
#include "ChainJoints.h"
#include "ChainMath.h"
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/ThreadPool.h"
#include "openmm/reference/ReferencePlatform.h"
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;
using namespace FibrePlugin::chain;

namespace {

// Eq. 3.31's denominator floor, a fraction of sum |R|^2 (chain.kinematics.GYRATION_FLOOR).
const double GYRATION_FLOOR = 1e-6;
// Relative slack on the wake window's faces (chain.hydro._WINDOW_SLACK).
const double WINDOW_SLACK = 1e-10;
// Translation drag standing in for "held at zero" when the deviation does not translate.
const double FROZEN = 1e30;
// Overlaps shallower than this (in radii) are round-off (chain.resistance.HARD_CORE_TOLERANCE).
const double HARD_CORE_TOLERANCE = 1e-10;
// The contact solve's margin (chain.resistance.HARD_CORE_MARGIN), and the ridge on its contact
// matrix's diagonal (relative), which keeps it positive definite where the contacts are redundant
// (q moves by about this fraction).
const double HARD_CORE_RIDGE = 1e-10;
const double HARD_CORE_MARGIN = 1e-6;
const double HARD_CORE_INFEASIBLE = 0.5 * HARD_CORE_MARGIN;

// exp(A) by scaling and squaring of its Taylor series (a 3 x 3 velocity gradient times dt).
Mat3 exponential(const Mat3& a) {
    double norm = 0;
    for (double x : a)
        norm = std::max(norm, std::abs(x));
    int squarings = 0;
    while (norm > 0.05 && squarings < 60) {
        norm *= 0.5;
        squarings++;
    }
    Mat3 scaled;
    for (int i = 0; i < 9; i++)
        scaled[i] = std::ldexp(a[i], -squarings);
    Mat3 sum = identity(), term = identity();
    for (int k = 1; k <= 20; k++) {
        term = multiply(term, scaled);
        for (double& x : term)
            x /= k;
        for (int i = 0; i < 9; i++)
            sum[i] += term[i];
    }
    for (int s = 0; s < squarings; s++)
        sum = multiply(sum, sum);
    return sum;
}

// Python's float modulo (the sign of the divisor), for PeriodicCell.tilt.
double pythonMod(double x, double m) {
    double r = std::fmod(x, m);
    if (r != 0 && ((m < 0) != (r < 0)))
        r += m;
    return r;
}

class ReferenceIntegrateFibreChainStepKernel : public IntegrateFibreChainStepKernel {
public:
    ReferenceIntegrateFibreChainStepKernel(std::string name, const Platform& platform)
        : IntegrateFibreChainStepKernel(name, platform), cachedRate(0), cachedDt(0) {}

    void initialize(const System& system, const FibreChainIntegrator& g, ContextImpl& context) override {
        nf = g.getNumFibres();
        ne = g.getBeadsPerFibre();
        a = g.radius;
        eta = g.viscosity;
        zeta = 6 * M_PI * eta * a;
        // The wake's target rows over the CPU platform's threads (each row is summed by one
        // thread in one order: the result does not depend on the count).
        threads = 1;
        if (context.getPlatform().getName() == "CPU")
            threads = std::stoi(context.getPlatform().getPropertyValue(context.getOwner(), "Threads"));
        if (threads > 1)
            pool.reset(new ThreadPool(threads));
    }

    void execute(ContextImpl& context, FibreChainIntegrator& g) override {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        std::vector<Vec3>& x = *data->positions;
        std::vector<Vec3>& v = *data->velocities;
        int n = nf * ne;
        periodic = g.usesCell();
        deforming = g.usesDeformingCell();
        shear = g.shear;
        rate = g.rate;
        double dt = g.strainStep / std::abs(rate);
        Mat3 K;
        for (int k = 0; k < 9; k++)
            K[k] = g.gradient[k] * rate;
        gradientNow = K;
        setLattice(g, shear);
        bool lubrication = g.usesLubrication(), interacting = lubrication || g.usesWake();
        bool solved = lubrication && g.implicit;
        const std::vector<Vec3>& F = g.deviationTotal ? g.forceTotal : g.forceInteraction;
        xOld = x;
        std::vector<Vec3> R(n), drift(nf), wDev(nf), com(nf), comNew(nf);
        for (int f = 0; f < nf; f++)
            com[f] = Vec3(g.com[3 * f], g.com[3 * f + 1], g.com[3 * f + 2]);
        for (int i = 0; i < n; i++)
            R[i] = x[i] - com[i / ne];
        // 1. translation: the exact affine motion of the centre, plus the interaction drift.
        if (g.translate)
            for (int f = 0; f < nf; f++) {
                Vec3 s;
                for (int b = 0; b < ne; b++)
                    s += F[f * ne + b];
                drift[f] = s / (ne * zeta);
            }
        if (rate != cachedRate || dt != cachedDt) {
            Mat3 kdt;
            for (int k = 0; k < 9; k++)
                kdt[k] = K[k] * dt;
            propagator = exponential(kdt);
            cachedRate = rate;
            cachedDt = dt;
            // The flow where the beads were over the step misses the mean flow along a fluid path by
            // O(K^3 dt^2) x; the correction makes affine motion drag-free (ChainEngine._propagator).
            // It is zero where K^2 = 0 (simple shear).
            Mat3 M = propagator, KK = multiply(K, K);
            if (g.rotation != FibreChainIntegrator::Euler)
                for (int k = 0; k < 9; k++)
                    M[k] = 0.5 * ((k % 4 == 0 ? 1.0 : 0.0) + propagator[k]);
            Mat3 KM = multiply(K, M);
            affineFix = std::any_of(KK.begin(), KK.end(), [](double v) { return v != 0.0; });
            for (int k = 0; k < 9; k++)
                fix[k] = (propagator[k] - (k % 4 == 0 ? 1.0 : 0.0)) / dt - KM[k];
        }
        for (int f = 0; f < nf; f++)
            comNew[f] = times(propagator, com[f]);
        // 2. rotation: Jeffery plus the deviational rate of the interaction moments.
        std::vector<Vec3> fLubSolved;
        if (!interacting && !g.deviationTotal) {
            // a fibre alone feels no interaction forces
        }
        else if (solved) {
            std::vector<Vec3> U;
            solveDeviation(g, xOld, com, R, K, U, wDev, fLubSolved);
            if (g.translate)
                drift = U;
        }
        else
            for (int f = 0; f < nf; f++) {
                Vec3 M;
                for (int b = 0; b < ne; b++)
                    M += R[f * ne + b].cross(F[f * ne + b]);
                wDev[f] = deviational(&R[f * ne], M, g);
            }
        if (g.haveContacts && g.contactRule && !solved)
            contactRule(g, com, wDev, drift);
        for (int f = 0; f < nf; f++)
            comNew[f] += drift[f] * dt;
        std::vector<Mat3> turn(nf);
        for (int f = 0; f < nf; f++) {
            Vec3 P = orientation(x, f);
            Vec3 w = jeffery(P, K, g.aspect[f]) + wDev[f];
            if (g.rotation == FibreChainIntegrator::Midpoint) {
                Vec3 half = times(rotation(w * (0.5 * dt)), P);
                w = jeffery(half, K, g.aspect[f]) + wDev[f];
            }
            turn[f] = rotation(w * dt);
            Mat3 frame;
            std::copy(g.frame.begin() + 9 * f, g.frame.begin() + 9 * f + 9, frame.begin());
            frame = multiply(turn[f], frame);
            std::copy(frame.begin(), frame.end(), g.frame.begin() + 9 * f);
            com[f] = comNew[f];
        }
        // 3. the beads on the new frames.
        for (int f = 0; f < nf; f++) {
            Mat3 frame;
            std::copy(g.frame.begin() + 9 * f, g.frame.begin() + 9 * f + 9, frame.begin());
            for (int i = f * ne; i < (f + 1) * ne; i++)
                x[i] = com[f] + times(frame, Vec3(g.offsets[3 * i], g.offsets[3 * i + 1], g.offsets[3 * i + 2]));
        }
        // ... elastic fibres in the shape their joints take.
        deform(g, x, turn, K, dt, com);
        // The lattice of the step's end for everything between the new positions (ChainEngine._step).
        shear = g.shear + rate * dt;
        setLattice(g, shear);
        if (g.hardCore && lubrication)
            g.statistics[2] += hardCore(g, x, com);
        // 4. velocities (3.32), and the flow where the beads were over the step.
        std::vector<Vec3> vUndisturbed(n), vDev(n);
        for (int i = 0; i < n; i++) {
            int f = i / ne;
            v[i] = (x[i] - xOld[i]) / dt;
            Vec3 at = g.rotation == FibreChainIntegrator::Euler ? x[i] : (xOld[i] + x[i]) * 0.5;
            vDev[i] = drift[f] + wDev[f].cross(x[i] - com[f]);
            Vec3 flow = times(K, at);
            if (affineFix)
                flow += times(fix, xOld[i]);
            vUndisturbed[i] = flow + vDev[i];
        }
        // 5. forces at the new positions.
        std::vector<Vec3> fLub(n), wake(n);
        g.contacts.clear();
        g.haveContacts = false;
        if (interacting) {
            if (g.usesWake())
                wakeVelocity(g, x, g.forceBare, wake);
            if (lubrication) {
                lubricationForces(g, x, v, fLub, g.contacts);
                g.haveContacts = true;
                g.statistics[0] += g.contacts.size();
                if (solved)
                    fLub = fLubSolved;
            }
        }
        g.wakeVelocity = wake;
        for (int i = 0; i < n; i++) {
            Vec3 drag = (v[i] - vUndisturbed[i]) * (-zeta);
            g.forceBare[i] = g.wakeLubrication ? drag + fLub[i] : drag;
            g.forceInteraction[i] = fLub[i] + wake[i] * zeta;
            g.forceTotal[i] = drag + fLub[i] - vDev[i] * zeta + wake[i] * zeta;
        }
        g.strain += g.strainStep;
        g.shear += rate * dt;
        // 6. re-entry (L955), in the cell of the new shear.
        if (periodic)
            reenter(g, x, v, com);
        for (int f = 0; f < nf; f++)
            for (int k = 0; k < 3; k++)
                g.com[3 * f + k] = com[f][k];
        context.setTime(context.getTime() + dt);
    }

private:
    // The elastic fibres' beads after the step (ChainEngine._deform). Thesis: the static response
    // of the straight chain on the new P to the previous step's total bead forces, rebuilt from the
    // middle connector with the centre kept, and P becomes the bent chord (A14). Consistent: the
    // previous shape turned with the fibre, then one implicit joint step under the loads it meets
    // moving rigidly over the step (drag relative to the flow plus the interaction forces).
    void deform(FibreChainIntegrator& g, std::vector<Vec3>& x, const std::vector<Mat3>& turn, const Mat3& K,
                double dt, const std::vector<Vec3>& com) const {
        int nj = ne - 2, m = nj / 2;
        std::vector<Vec3> rho(std::max(nj, 0)), pre(ne), loads(ne), bent(ne);
        for (int f = 0; f < nf; f++) {
            if (!g.elastic[f])
                continue;
            double kb = g.bendingStiffness[f], kt = g.torsionStiffness[f], b = g.spacing[f];
            double* stored = &g.joints[3 * nj * f];
            Vec3* xf = &x[f * ne];
            if (g.jointMode == FibreChainIntegrator::Thesis) {
                quasiStaticRotations(xf, &g.forceTotal[f * ne], ne, kb, kt, rho.data());
                chainFromRotations(xf[m + 1] - xf[m], rho.data(), ne, b, com[f], bent.data());
                Vec3 chord = bent[ne - 1] - bent[0];
                chord = chord / std::sqrt(chord.dot(chord));
                Mat3 frame, r;
                std::copy(g.frame.begin() + 9 * f, g.frame.begin() + 9 * f + 9, frame.begin());
                rotationBetween(Vec3(frame[0], frame[3], frame[6]), chord, r.data());
                frame = multiply(r, frame);
                std::copy(frame.begin(), frame.end(), g.frame.begin() + 9 * f);
            }
            else {
                const Vec3* xo = &xOld[f * ne];
                for (int j = 0; j < nj; j++)
                    rho[j] = times(turn[f], Vec3(stored[3 * j], stored[3 * j + 1], stored[3 * j + 2]));
                Vec3 dMid = times(turn[f], xo[m + 1] - xo[m]);
                chainFromRotations(dMid, rho.data(), ne, b, com[f], pre.data());
                for (int mu = 0; mu < ne; mu++)
                    loads[mu] = ((pre[mu] - xo[mu]) / dt - times(K, (xo[mu] + pre[mu]) * 0.5)) * (-zeta) +
                                g.forceInteraction[f * ne + mu];
                implicitJointStep(pre.data(), rho.data(), loads.data(), ne, kb, kt, zeta, dt);
                chainFromRotations(dMid, rho.data(), ne, b, com[f], bent.data());
            }
            for (int mu = 0; mu < ne; mu++)
                xf[mu] = bent[mu];
            for (int j = 0; j < nj; j++)
                for (int k = 0; k < 3; k++)
                    stored[3 * j + k] = rho[j][k];
        }
    }

    // The lattice at shear s (ChainEngine.lattice): the Lees-Edwards cell and its tilt, or the
    // deforming cell's edges L_i exp(K_ii s) untilted, with the wake's window following them where
    // asked; refused once too thin for lubrication's reach (PeriodicCell.check_reach's 0.4).
    void setLattice(const FibreChainIntegrator& g, double s) {
        for (int k = 0; k < 3; k++) {
            box[k] = deforming ? g.cell[k] * std::exp(g.gradient[4 * k] * s) : g.cell[k];
            windowNow[k] = deforming && g.windowFollowsCell ? box[k] : g.window[k];
        }
        delta = periodic && !deforming ? tilt(g, s) : 0.0;
        if (deforming && g.usesLubrication()) {
            double reach = 2 * a + g.lubricationCutoff, thinnest = std::min(box[0], std::min(box[1], box[2]));
            if (reach > 0.4 * thinnest)
                throw OpenMMException("FibreChainIntegrator: the cell deforming with the extension is " +
                                      std::to_string(thinnest) + " across at shear " + std::to_string(s) +
                                      ", too thin for lubrication's reach " + std::to_string(reach));
        }
    }

    static double tilt(const FibreChainIntegrator& g, double s) {
        double lx = g.cell[0], ly = g.cell[1];
        return pythonMod(s * ly + 0.5 * lx, lx) - 0.5 * lx;
    }

    Vec3 orientation(const std::vector<Vec3>& x, int f) const {
        Vec3 d = x[f * ne + ne - 1] - x[f * ne];
        return d / std::sqrt(d.dot(d));
    }

    // Eq. 3.29: w_J = P x [ (r^2/(r^2+1)) K.P - (1/(r^2+1)) K^T.P ].
    static Vec3 jeffery(const Vec3& P, const Mat3& K, double aspect) {
        double r2 = aspect * aspect;
        return P.cross(times(K, P) * (r2 / (r2 + 1.0)) - transposedTimes(K, P) * (1.0 / (r2 + 1.0)));
    }

    // I_g = sum (|R|^2 delta - R R) over a fibre's beads, and its floor.
    Mat3 gyration(const Vec3* R, double& floor) const {
        Mat3 ig = {0, 0, 0, 0, 0, 0, 0, 0, 0};
        double r2 = 0;
        for (int b = 0; b < ne; b++) {
            double q = R[b].dot(R[b]);
            r2 += q;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    ig[3 * i + j] += (i == j ? q : 0.0) - R[b][i] * R[b][j];
        }
        floor = GYRATION_FLOOR * r2;
        return ig;
    }

    // Eqs. 3.30-3.31 (chain.kinematics.deviational_angular_velocity).
    Vec3 deviational(const Vec3* R, const Vec3& M, FibreChainIntegrator& g) const {
        double floor;
        Mat3 ig = gyration(R, floor);
        if (g.tensorDeviation) {
            double ev[3];
            Mat3 vec;
            symmetricEigen(ig, ev, vec);
            Vec3 w;
            for (int k = 0; k < 3; k++) {
                if (ev[k] < floor)
                    g.statistics[3] += 1;
                Vec3 e(vec[k], vec[3 + k], vec[6 + k]);
                w += e * (e.dot(M) / std::max(ev[k], floor));
            }
            return w / zeta;
        }
        double norm = std::sqrt(M.dot(M));
        if (norm == 0)
            return Vec3();
        Vec3 m = M / norm;
        double q = m.dot(times(ig, m));
        if (q < floor)
            g.statistics[3] += 1;
        return M / (zeta * std::max(q, floor));
    }

    // NumPy's rint(u / length), skipped where it is 0 (|u| <= length / 2 rounds to 0, half to even).
    static double nearest(double u, double length) {
        return std::abs(u) <= 0.5 * length ? 0.0 : std::nearbyint(u / length);
    }

    // d = x_i - x_j replaced by its nearest image (PeriodicCell.minimum_image: z, y, then x).
    Vec3 minimumImage(Vec3 d, const FibreChainIntegrator& g) const {
        if (!periodic)
            return d;
        d[2] -= nearest(d[2], box[2]) * box[2];
        double ny = nearest(d[1], box[1]);
        d[0] -= ny * delta;
        d[1] -= ny * box[1];
        d[0] -= nearest(d[0], box[0]) * box[0];
        return d;
    }

    struct Pair {
        int i, j;
        Vec3 d;
        double gap;
    };

    // Bead pairs (i < j) with gap h - 2a <= cutoff (chain.hydro.bead_pairs): beads of different
    // fibres, and of one fibre only where the nearest copy is an image. In ascending (i, j) order.
    void beadPairs(const std::vector<Vec3>& x, double cutoff, const FibreChainIntegrator& g, std::vector<Pair>& out) const {
        out.clear();
        int n = (int) x.size();
        double reach = 2 * a + cutoff;
        std::vector<std::pair<int, int>> candidates;
        if (!cellList(x, reach, g, candidates)) {
            for (int i = 0; i < n; i++)
                for (int j = i + 1; j < n; j++)
                    testPair(x, i, j, reach, cutoff, g, out);
            return;
        }
        std::sort(candidates.begin(), candidates.end());
        for (const std::pair<int, int>& c : candidates)
            testPair(x, c.first, c.second, reach, cutoff, g, out);
    }

    void testPair(const std::vector<Vec3>& x, int i, int j, double reach, double cutoff, const FibreChainIntegrator& g,
                  std::vector<Pair>& out) const {
        Vec3 raw = x[i] - x[j];
        Vec3 d = minimumImage(raw, g);
        if (std::abs(d[0]) > reach || std::abs(d[1]) > reach || std::abs(d[2]) > reach)
            return;
        double r2 = d.dot(d);
        if (r2 > reach * reach)
            return;
        if (i / ne == j / ne) {
            if (!periodic)
                return;
            double tolerance = 1e-9 * std::min(box[0], std::min(box[1], box[2]));
            Vec3 e = d - raw;
            if (!(std::abs(e[0]) > tolerance || std::abs(e[1]) > tolerance || std::abs(e[2]) > tolerance))
                return;
        }
        double gap = std::sqrt(r2) - 2 * a;
        if (gap <= cutoff)
            out.push_back({i, j, d, gap});
    }

    // Candidate pairs (i < j) within reach, from a cell list in the sheared coordinates
    // (x - t y, y, z) where the Lees-Edwards lattice is rectangular (distances there are at most
    // sqrt(1 + |t| + t^2) times the true ones, as PeriodicCell.pairs_within). False (no list)
    // in free space or where the cell holds fewer than 3 list cells along an edge.
    bool cellList(const std::vector<Vec3>& x, double reach, const FibreChainIntegrator& g,
                  std::vector<std::pair<int, int>>& out) const {
        if (!periodic)
            return false;
        double t = delta / box[1];
        double range = reach * std::sqrt(1 + std::abs(t) + t * t) * (1 + 1e-12);
        int cells[3];
        for (int k = 0; k < 3; k++) {
            cells[k] = (int) std::floor(box[k] / range);
            if (cells[k] < 3)
                return false;
        }
        int n = (int) x.size();
        std::vector<int> home(n);
        std::vector<std::vector<int>> bins((size_t) cells[0] * cells[1] * cells[2]);
        for (int i = 0; i < n; i++) {
            double s[3] = {x[i][0] - t * x[i][1], x[i][1], x[i][2]};
            int c[3];
            for (int k = 0; k < 3; k++) {
                double u = s[k] - box[k] * std::floor(s[k] / box[k]);
                c[k] = std::min(cells[k] - 1, std::max(0, (int) (u / box[k] * cells[k])));
            }
            home[i] = (c[0] * cells[1] + c[1]) * cells[2] + c[2];
            bins[home[i]].push_back(i);
        }
        for (int i = 0; i < n; i++) {
            int h = home[i], c0 = h / (cells[1] * cells[2]), c1 = (h / cells[2]) % cells[1], c2 = h % cells[2];
            for (int d0 = -1; d0 <= 1; d0++)
                for (int d1 = -1; d1 <= 1; d1++)
                    for (int d2 = -1; d2 <= 1; d2++) {
                        int b = (((c0 + d0 + cells[0]) % cells[0]) * cells[1] + (c1 + d1 + cells[1]) % cells[1]) * cells[2] +
                                (c2 + d2 + cells[2]) % cells[2];
                        for (int j : bins[b])
                            if (j > i)
                                out.push_back({i, j});
                    }
        }
        return true;
    }

    // The velocity of the image j' = j + s relative to j, s = (x_i - x_j) - d: Lees-Edwards layers
    // move at +rate L_y along x each, a deforming cell's images at K s (chain.hydro.image_velocity).
    Vec3 imageVelocity(const std::vector<Vec3>& x, const Pair& p) const {
        if (!periodic)
            return Vec3();
        Vec3 s = (x[p.i] - x[p.j]) - p.d;
        return deforming ? times(gradientNow, s) : Vec3(rate * s[1], 0.0, 0.0);
    }

    // The lagged squeeze force of eq. 3.10 and the contacts (chain.hydro.lubrication_forces).
    void lubricationForces(const FibreChainIntegrator& g, const std::vector<Vec3>& x, const std::vector<Vec3>& v,
                           std::vector<Vec3>& f, std::vector<FibreChainIntegrator::Contact>& contacts) const {
        std::vector<Pair> pairs;
        beadPairs(x, g.lubricationCutoff, g, pairs);
        for (const Pair& p : pairs) {
            double h = std::sqrt(p.d.dot(p.d));
            Vec3 rhat = p.d / h;
            Vec3 rel = v[p.i] - v[p.j];
            rel -= imageVelocity(x, p);
            if (p.gap >= g.contactGap && p.gap <= g.lubricationCutoff) {
                double c = g.coefficient * eta * a * a / p.gap;
                Vec3 force = rhat * (-c * rhat.dot(rel));
                f[p.i] += force;
                f[p.j] -= force;
            }
            if (p.gap < g.contactGap)
                contacts.push_back({p.i, p.j, rhat});
        }
    }

    // The contact rule (chain.hydro.contact_projection, translation_projection): one sweep each.
    void contactRule(FibreChainIntegrator& g, const std::vector<Vec3>& com, std::vector<Vec3>& w, std::vector<Vec3>& u) const {
        for (const FibreChainIntegrator::Contact& c : g.contacts)
            for (int side = 0; side < 2; side++) {
                int bead = side == 0 ? c.i : c.j, f = bead / ne;
                Vec3 normal = side == 0 ? c.normal : -c.normal;
                Vec3 R = xOld[bead] - com[f];
                Vec3 axis = R.cross(normal);
                double size = std::sqrt(axis.dot(axis));
                if (size <= 1e-12 * (std::sqrt(R.dot(R)) + 1.0))
                    continue;
                Vec3 e = axis / size;
                double we = w[f].dot(e);
                if (we < 0) {
                    w[f] -= e * we;
                    g.statistics[1] += 1;
                }
            }
        if (!g.translate)
            return;
        for (const FibreChainIntegrator::Contact& c : g.contacts)
            for (int side = 0; side < 2; side++) {
                int f = (side == 0 ? c.i : c.j) / ne;
                Vec3 normal = side == 0 ? c.normal : -c.normal;
                double un = u[f].dot(normal);
                if (un < 0) {
                    u[f] -= normal * un;
                    g.statistics[1] += 1;
                }
            }
    }

    // The deviational motion of every fibre solved with the lubrication it meets in the same step
    // (chain.resistance.implicit_deviation): (Z + sum c g g^T) q = -sum c s0 g + J^T (zeta V').
    void solveDeviation(const FibreChainIntegrator& g, const std::vector<Vec3>& x, const std::vector<Vec3>& com,
                        const std::vector<Vec3>& R, const Mat3& K, std::vector<Vec3>& U, std::vector<Vec3>& W,
                        std::vector<Vec3>& fLub) const {
        int n = nf * ne, m = 6 * nf;
        std::vector<double> A((size_t) m * m, 0.0), b(m, 0.0);
        std::vector<Vec3> v0(n);
        for (int f = 0; f < nf; f++) {
            Vec3 wJ = jeffery(orientation(x, f), K, g.aspect[f]);
            Vec3 affine = times(K, com[f]);
            for (int k = 0; k < ne; k++)
                v0[f * ne + k] = affine + wJ.cross(R[f * ne + k]);
            double floor, ev[3];
            Mat3 vec, ig = gyration(&R[f * ne], floor);
            symmetricEigen(ig, ev, vec);
            for (int i = 0; i < 3; i++) {
                A[(size_t) (6 * f + i) * m + 6 * f + i] = g.translate ? ne * zeta : FROZEN;
                for (int j = 0; j < 3; j++) {
                    double s = 0;
                    for (int k = 0; k < 3; k++)
                        s += vec[3 * i + k] * std::max(ev[k], floor) * vec[3 * j + k];
                    A[(size_t) (6 * f + 3 + i) * m + 6 * f + 3 + j] = zeta * s;
                }
            }
            Vec3 force, moment;
            for (int k = 0; k < ne; k++) {
                Vec3 q = g.wakeVelocity[f * ne + k] * zeta;
                force += q;
                moment += R[f * ne + k].cross(q);
            }
            for (int k = 0; k < 3; k++) {
                if (g.translate)
                    b[6 * f + k] = force[k];
                b[6 * f + 3 + k] = moment[k];
            }
        }
        std::vector<Pair> pairs;
        beadPairs(x, g.lubricationCutoff, g, pairs);
        std::vector<double> cs(pairs.size()), s0(pairs.size()), vals(12 * pairs.size());
        std::vector<int> cols(12 * pairs.size());
        double shift = g.shifted ? 1.0 / g.lubricationCutoff : 0.0;
        for (size_t p = 0; p < pairs.size(); p++) {
            const Pair& q = pairs[p];
            double h = std::sqrt(q.d.dot(q.d));
            Vec3 nh = q.d / h;
            double c = g.coefficient * eta * a * a * (1.0 / std::max(q.gap, g.contactGap) - shift);
            Vec3 rel = v0[q.i] - v0[q.j];
            rel -= imageVelocity(x, q);
            cs[p] = c;
            s0[p] = nh.dot(rel);
            Vec3 ri = R[q.i].cross(nh), rj = R[q.j].cross(nh);
            double* g12 = &vals[12 * p];
            int* c12 = &cols[12 * p];
            int fi = q.i / ne, fj = q.j / ne;
            for (int k = 0; k < 3; k++) {
                g12[k] = nh[k];
                g12[3 + k] = ri[k];
                g12[6 + k] = -nh[k];
                g12[9 + k] = -rj[k];
            }
            for (int k = 0; k < 6; k++) {
                c12[k] = 6 * fi + k;
                c12[6 + k] = 6 * fj + k;
            }
            for (int r = 0; r < 12; r++) {
                for (int s = 0; s < 12; s++)
                    A[(size_t) c12[r] * m + c12[s]] += c * g12[r] * g12[s];
                b[c12[r]] -= c * s0[p] * g12[r];
            }
        }
        solveByComponents(A, b, pairs);
        fLub.assign(n, Vec3());
        for (size_t p = 0; p < pairs.size(); p++) {
            double s = s0[p];
            for (int k = 0; k < 12; k++)
                s += vals[12 * p + k] * b[cols[12 * p + k]];
            Vec3 nh = pairs[p].d / std::sqrt(pairs[p].d.dot(pairs[p].d));
            Vec3 force = nh * (-cs[p] * s);
            fLub[pairs[p].i] += force;
            fLub[pairs[p].j] -= force;
        }
        U.assign(nf, Vec3());
        W.assign(nf, Vec3());
        for (int f = 0; f < nf; f++) {
            if (g.translate)
                U[f] = Vec3(b[6 * f], b[6 * f + 1], b[6 * f + 2]);
            W[f] = Vec3(b[6 * f + 3], b[6 * f + 4], b[6 * f + 5]);
        }
    }

    // A q = b where A couples fibres only through lubrication pairs: each connected set of fibres
    // is its own dense solve (a lone fibre's 6 x 6 block, a cluster's 6k x 6k), q written over b.
    void solveByComponents(const std::vector<double>& A, std::vector<double>& b, const std::vector<Pair>& pairs) const {
        int m = 6 * nf;
        std::vector<int> root(nf);
        for (int f = 0; f < nf; f++)
            root[f] = f;
        auto find = [&](int f) {
            while (root[f] != f)
                f = root[f] = root[root[f]];
            return f;
        };
        for (const Pair& p : pairs) {
            int u = find(p.i / ne), w = find(p.j / ne);
            if (u != w)
                root[std::max(u, w)] = std::min(u, w);
        }
        std::vector<std::vector<int>> members(nf);
        for (int f = 0; f < nf; f++)
            members[find(f)].push_back(f);
        for (const std::vector<int>& group : members) {
            if (group.empty())
                continue;
            int k = 6 * (int) group.size();
            std::vector<int> index;
            for (int f : group)
                for (int c = 0; c < 6; c++)
                    index.push_back(6 * f + c);
            std::vector<double> sub((size_t) k * k), rhs(k);
            for (int r = 0; r < k; r++) {
                rhs[r] = b[index[r]];
                for (int c = 0; c < k; c++)
                    sub[(size_t) r * k + c] = A[(size_t) index[r] * m + index[c]];
            }
            if (group.size() <= 4) {
                if (!cholesky(sub, rhs, k))
                    throw OpenMMException("FibreChainIntegrator: the lubrication resistance matrix is not positive definite");
            }
            else
                sparseCholeskySolve(sub, rhs, group, pairs);
            for (int r = 0; r < k; r++)
                b[index[r]] = rhs[r];
        }
    }

    // The solve of one cluster of g fibres (6 x 6 blocks, A = sub, k = 6 g, rows in the order of
    // group) as a block-sparse Cholesky factorisation: the fibres eliminated in minimum-degree
    // order (fewest neighbours in the elimination graph first; ties by position), and only the
    // blocks of L that the elimination graph fills are computed. A dense cluster of 90 fibres is
    // 540 x 540; with this order most of its blocks stay zero.
    void sparseCholeskySolve(const std::vector<double>& A, std::vector<double>& rhs, const std::vector<int>& group,
                             const std::vector<Pair>& pairs) const {
        int g = (int) group.size(), k = 6 * g;
        std::vector<int> local(nf, -1);
        for (int q = 0; q < g; q++)
            local[group[q]] = q;
        std::vector<char> edge((size_t) g * g, 0);
        for (const Pair& p : pairs) {
            int u = local[p.i / ne], w = local[p.j / ne];
            if (u >= 0 && w >= 0 && u != w)
                edge[(size_t) u * g + w] = edge[(size_t) w * g + u] = 1;
        }
        // minimum-degree order, and the pattern it leaves (fills included)
        std::vector<int> order, position(g, -1);
        std::vector<char> done(g, 0);
        for (int step = 0; step < g; step++) {
            int best = -1, fewest = g + 1;
            for (int u = 0; u < g; u++) {
                if (done[u])
                    continue;
                int degree = 0;
                for (int w = 0; w < g; w++)
                    degree += (!done[w] && edge[(size_t) u * g + w]);
                if (degree < fewest) {
                    fewest = degree;
                    best = u;
                }
            }
            std::vector<int> around;
            for (int w = 0; w < g; w++)
                if (!done[w] && edge[(size_t) best * g + w])
                    around.push_back(w);
            for (int u : around)
                for (int w : around)
                    if (u != w)
                        edge[(size_t) u * g + w] = 1;
            done[best] = 1;
            position[best] = step;
            order.push_back(best);
        }
        // nonzero block columns of each block row of L (in the new order), the diagonal last
        std::vector<std::vector<int>> columns(g);
        for (int p = 0; p < g; p++) {
            for (int q = 0; q < p; q++)
                if (edge[(size_t) order[p] * g + order[q]])
                    columns[p].push_back(q);
            columns[p].push_back(p);
        }
        // L, dense storage in the new order; left-looking over the nonzero blocks only
        std::vector<double> L((size_t) k * k, 0.0);
        auto at = [&](int i, int j) -> double& { return L[(size_t) i * k + j]; };
        for (int p = 0; p < g; p++)
            for (int q : columns[p])
                for (int a = 0; a < 6; a++)
                    for (int c = 0; c < 6; c++)
                        at(6 * p + a, 6 * q + c) = A[(size_t) (6 * order[p] + a) * k + 6 * order[q] + c];
        std::vector<char> inRow(g, 0);
        for (int p = 0; p < g; p++) {
            for (int q : columns[p])
                inRow[q] = 1;
            for (int q : columns[p]) {
                std::vector<int> common;
                for (int r : columns[q])
                    if (r < q && inRow[r])
                        common.push_back(r);
                for (int a = 0; a < 6; a++) {
                    int i = 6 * p + a;
                    for (int c = 0; c < 6 && (q < p || c <= a); c++) {
                        int j = 6 * q + c;
                        double s = at(i, j);
                        for (int r : common)
                            for (int e = 6 * r; e < 6 * r + 6; e++)
                                s -= at(i, e) * at(j, e);
                        for (int e = 6 * q; e < j; e++)
                            s -= at(i, e) * at(j, e);
                        if (i == j) {
                            if (!(s > 0))
                                throw OpenMMException("FibreChainIntegrator: the lubrication resistance matrix is not "
                                                      "positive definite");
                            at(i, j) = std::sqrt(s);
                        }
                        else
                            at(i, j) = s / at(j, j);
                    }
                }
            }
            for (int q : columns[p])
                inRow[q] = 0;
        }
        std::vector<double> y(k);
        for (int p = 0; p < g; p++)
            for (int a = 0; a < 6; a++)
                y[6 * p + a] = rhs[6 * order[p] + a];
        for (int p = 0; p < g; p++)          // L y' = y
            for (int a = 0; a < 6; a++) {
                int i = 6 * p + a;
                double s = y[i];
                for (int q : columns[p])
                    for (int e = 6 * q; e < std::min(6 * q + 6, i); e++)
                        s -= at(i, e) * y[e];
                y[i] = s / at(i, i);
            }
        for (int p = g - 1; p >= 0; p--)     // L^T x = y', over the rows below that reach column p
            for (int a = 5; a >= 0; a--) {
                int i = 6 * p + a;
                double s = y[i];
                for (int e = i + 1; e < 6 * p + 6; e++)
                    s -= at(e, i) * y[e];
                for (int r = p + 1; r < g; r++)
                    if (edge[(size_t) order[r] * g + order[p]])
                        for (int e = 6 * r; e < 6 * r + 6; e++)
                            s -= at(e, i) * y[e];
                y[i] = s / at(i, i);
            }
        for (int p = 0; p < g; p++)
            for (int a = 0; a < 6; a++)
                rhs[6 * order[p] + a] = y[6 * p + a];
    }

    // Move overlapping fibres apart, whole (chain.resistance.hard_core): every contact at once,
    // translated and turned (contacts), or each fibre pushed along its deepest overlap (push). The
    // turns carry the frames and the elastic fibres' joint rotations. Returns the overlaps met.
    int hardCore(FibreChainIntegrator& g, std::vector<Vec3>& x, std::vector<Vec3>& com) const {
        int moves = 0;
        bool contacts = g.hardCoreSolve == FibreChainIntegrator::Contacts;
        double reach = contacts ? g.lubricationCutoff : 0.0;   // the contact solve's constraints
        std::vector<Pair> pairs;
        for (int sweep = 0; sweep < 3; sweep++) {
            beadPairs(x, reach, g, pairs);
            int over = 0;
            for (const Pair& p : pairs)
                if (p.gap < -HARD_CORE_TOLERANCE * a)
                    over++;
            if (over == 0)
                break;
            moves += over;
            if (!contacts || !contactStep(g, x, com, pairs))   // the push, asked for or where the contacts cannot all be met
                push(x, com, pairs);
        }
        return moves;
    }

    // One pass of the push rule (chain.resistance._push).
    void push(std::vector<Vec3>& x, std::vector<Vec3>& com, const std::vector<Pair>& pairs) const {
        std::vector<Vec3> shift(nf);
        std::vector<double> size(nf, 0.0);
        for (const Pair& p : pairs) {
            if (!(p.gap < -HARD_CORE_TOLERANCE * a))
                continue;
            Vec3 push = p.d / std::sqrt(p.d.dot(p.d)) * (-0.5 * p.gap);
            double s = push.dot(push);
            int fi = p.i / ne, fj = p.j / ne;
            if (s > size[fi]) {
                shift[fi] = push;
                size[fi] = s;
            }
            if (fi != fj && s > size[fj]) {
                shift[fj] = -push;
                size[fj] = s;
            }
        }
        for (size_t i = 0; i < x.size(); i++)
            x[i] += shift[i / ne];
        for (int f = 0; f < nf; f++)
            com[f] += shift[f];
    }

    // One pass of the contact solve (chain.resistance.contact_displacements): the constraints are
    // the pairs on fibres that overlap, gap + n . (dr_i - dr_j) >= 0 with dr = t + theta x R; the
    // displacements q = M^-1 J^T lambda of least drag, lambda from the active set; each fibre then
    // moved by t and turned by exp(theta) about its centre. False (nothing moved) where the
    // constraints cannot all be met to first order.
    bool contactStep(FibreChainIntegrator& g, std::vector<Vec3>& x, std::vector<Vec3>& com,
                     const std::vector<Pair>& all) const {
        std::vector<char> moving(nf, 0);
        for (const Pair& p : all)
            if (p.gap < -HARD_CORE_TOLERANCE * a)
                moving[p.i / ne] = moving[p.j / ne] = 1;
        // The constraints, and the fibres they touch (the overlapping ones and their neighbours).
        std::vector<Pair> pairs;
        std::vector<char> involved(nf, 0);
        for (const Pair& p : all)
            if (moving[p.i / ne] || moving[p.j / ne]) {
                pairs.push_back(p);
                involved[p.i / ne] = involved[p.j / ne] = 1;
            }
        int m = (int) pairs.size();
        // M^-1 per fibre: 1 / NE for translation, I_g^-1 (floored) for rotation.
        std::vector<Mat3> inv(nf);
        for (int f = 0; f < nf; f++) {
            if (!involved[f])
                continue;
            std::vector<Vec3> R(ne);
            for (int b = 0; b < ne; b++)
                R[b] = x[f * ne + b] - com[f];
            double floor, ev[3];
            Mat3 vec, ig = gyration(R.data(), floor);
            symmetricEigen(ig, ev, vec);
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++) {
                    double s = 0;
                    for (int k = 0; k < 3; k++)
                        s += vec[3 * i + k] * vec[3 * j + k] / std::max(ev[k], floor);
                    inv[f][3 * i + j] = s;
                }
        }
        // Each pair's rows over its two fibres (summed where they are one fibre), and M^-1 J^T.
        struct Row {
            int fibre[2];
            Vec3 t[2], w[2], mt[2], mw[2];   // J's translation / rotation parts, and M^-1 applied
        };
        std::vector<Row> rows(m);
        std::vector<std::vector<std::pair<int, int>>> touching(nf);   // (pair, side) on each fibre
        for (int c = 0; c < m; c++) {
            const Pair& p = pairs[c];
            Vec3 nh = p.d / std::sqrt(p.d.dot(p.d));
            int fi = p.i / ne, fj = p.j / ne;
            Row& r = rows[c];
            r.fibre[0] = fi;
            r.t[0] = nh;
            r.w[0] = (x[p.i] - com[fi]).cross(nh);
            r.fibre[1] = fj;
            r.t[1] = -nh;
            r.w[1] = -((x[p.j] - com[fj]).cross(nh));
            if (fi == fj) {   // a fibre and its own image: one block
                r.t[0] += r.t[1];
                r.w[0] += r.w[1];
                r.fibre[1] = -1;
            }
            for (int s = 0; s < 2; s++)
                if (r.fibre[s] >= 0) {
                    r.mt[s] = r.t[s] / ne;
                    r.mw[s] = times(inv[r.fibre[s]], r.w[s]);
                    touching[r.fibre[s]].push_back(std::make_pair(c, s));
                }
        }
        std::vector<double> A((size_t) m * m, 0.0), gap(m);
        for (int c = 0; c < m; c++) {
            gap[c] = pairs[c].gap - HARD_CORE_MARGIN * a;
            for (int s = 0; s < 2; s++) {
                int f = rows[c].fibre[s];
                if (f < 0)
                    continue;
                for (const std::pair<int, int>& e : touching[f]) {
                    const Row& o = rows[e.first];
                    A[(size_t) c * m + e.first] += rows[c].mt[s].dot(o.t[e.second]) + rows[c].mw[s].dot(o.w[e.second]);
                }
            }
        }
        for (int c = 0; c < m; c++)
            A[(size_t) c * m + c] *= 1.0 + HARD_CORE_RIDGE;
        std::vector<double> lambda = contactMultipliers(A, gap, m, HARD_CORE_TOLERANCE * a);
        std::vector<Vec3> t(nf), theta(nf);
        for (int c = 0; c < m; c++)
            for (int s = 0; s < 2; s++)
                if (rows[c].fibre[s] >= 0) {
                    t[rows[c].fibre[s]] += rows[c].mt[s] * lambda[c];
                    theta[rows[c].fibre[s]] += rows[c].mw[s] * lambda[c];
                }
        // fibres crossed through each other: constraints no rigid move meets to first order (the
        // ridge left them short), and the pass pushes instead (chain.resistance.HARD_CORE_INFEASIBLE)
        for (int c = 0; c < m; c++) {
            double reached = pairs[c].gap;
            for (int s = 0; s < 2; s++)
                if (rows[c].fibre[s] >= 0)
                    reached += rows[c].t[s].dot(t[rows[c].fibre[s]]) + rows[c].w[s].dot(theta[rows[c].fibre[s]]);
            if (reached < HARD_CORE_MARGIN * a - HARD_CORE_INFEASIBLE * a)
                return false;
        }
        int nj = ne - 2;
        for (int f = 0; f < nf; f++) {
            if (!involved[f])
                continue;
            Mat3 q = rotation(theta[f]);
            Vec3 centre = com[f];
            com[f] = centre + t[f];
            for (int b = f * ne; b < (f + 1) * ne; b++)
                x[b] = com[f] + times(q, x[b] - centre);
            Mat3 frame;
            std::copy(g.frame.begin() + 9 * f, g.frame.begin() + 9 * f + 9, frame.begin());
            frame = multiply(q, frame);
            std::copy(frame.begin(), frame.end(), g.frame.begin() + 9 * f);
            if (g.elastic[f])
                for (int j = 0; j < nj; j++) {
                    double* r = &g.joints[3 * nj * f + 3 * j];
                    Vec3 turned = times(q, Vec3(r[0], r[1], r[2]));
                    for (int k = 0; k < 3; k++)
                        r[k] = turned[k];
                }
        }
        return true;
    }

    // lambda >= 0 with w = gap + A lambda >= -tolerance and lambda w = 0 (A positive definite): the
    // least of 1/2 lambda.A.lambda + gap.lambda over lambda >= 0 by Lawson and Hanson's active set
    // (NNLS, ch. 23), the Cholesky factor of the free block grown a row at a time. Each round frees
    // the most violated pair; the inner loop solves the free set and, where a multiplier would turn
    // negative, steps back to where the first reaches zero and fixes it there. The q it gives is
    // the least-distance one chain.resistance.contact_displacements finds by nnls.
    static std::vector<double> contactMultipliers(const std::vector<double>& A, const std::vector<double>& gap, int m,
                                                  double tolerance) {
        std::vector<int> set;                 // the free pairs, in the order freed
        std::vector<double> L;                // packed lower Cholesky factor of A over set
        std::vector<char> isFree(m, 0), skip(m, 0);
        std::vector<double> lambda(m, 0.0);
        // append pair c to the factor; false where it is dependent on the set to round-off
        auto grow = [&](int c) {
            int k = (int) set.size();
            std::vector<double> row(k + 1);
            double d = A[(size_t) c * m + c];
            for (int r = 0; r < k; r++) {
                double v = A[(size_t) set[r] * m + c];
                const double* Lr = &L[(size_t) r * (r + 1) / 2];
                for (int q = 0; q < r; q++)
                    v -= Lr[q] * row[q];
                row[r] = v / Lr[r];
                d -= row[r] * row[r];
            }
            if (!(d > 1e-3 * HARD_CORE_RIDGE * A[(size_t) c * m + c]))
                return false;
            row[k] = std::sqrt(d);
            L.insert(L.end(), row.begin(), row.end());
            set.push_back(c);
            isFree[c] = 1;
            return true;
        };
        auto solve = [&]() {
            int k = (int) set.size();
            std::vector<double> z(k);
            for (int r = 0; r < k; r++) {
                double v = -gap[set[r]];
                const double* Lr = &L[(size_t) r * (r + 1) / 2];
                for (int q = 0; q < r; q++)
                    v -= Lr[q] * z[q];
                z[r] = v / Lr[r];
            }
            for (int r = k - 1; r >= 0; r--) {
                double v = z[r];
                for (int q = r + 1; q < k; q++)
                    v -= L[(size_t) q * (q + 1) / 2 + r] * z[q];
                z[r] = v / L[(size_t) r * (r + 1) / 2 + r];
            }
            return z;
        };
        int rounds = 3 * m + 50;
        for (int round = 0;; round++) {
            if (round == rounds)
                throw OpenMMException("the hard core's contact problem (" + std::to_string(m) + " pairs) did not settle in " +
                                      std::to_string(rounds) + " rounds; a smaller time step leaves shallower overlaps to separate");
            int worst = -1;
            double most = -tolerance;
            for (int c = 0; c < m; c++) {
                if (isFree[c] || skip[c])
                    continue;
                double w = gap[c];
                for (int q : set)
                    w += A[(size_t) c * m + q] * lambda[q];
                if (w < most) {
                    most = w;
                    worst = c;
                }
            }
            if (worst < 0)
                break;
            if (!grow(worst)) {
                skip[worst] = 1;
                continue;
            }
            for (int inner = 0; inner <= m; inner++) {
                std::vector<double> z = solve();
                int k = (int) set.size(), block = -1;
                double alpha = 1.0;
                for (int r = 0; r < k; r++)
                    if (z[r] <= 0.0) {
                        double room = lambda[set[r]] - z[r];
                        double ratio = room > 0.0 ? lambda[set[r]] / room : 0.0;
                        if (block < 0 || ratio < alpha) {
                            alpha = ratio;
                            block = r;
                        }
                    }
                if (block < 0) {
                    for (int r = 0; r < k; r++)
                        lambda[set[r]] = z[r];
                    break;
                }
                for (int r = 0; r < k; r++)
                    lambda[set[r]] += alpha * (z[r] - lambda[set[r]]);
                lambda[set[block]] = 0.0;
                // drop every pair at zero and refactor the rest
                std::vector<int> kept;
                for (int c : set) {
                    if (lambda[c] > 0.0)
                        kept.push_back(c);
                    else {
                        lambda[c] = 0.0;
                        isFree[c] = 0;
                    }
                }
                set.clear();
                L.clear();
                for (int c : kept)
                    if (!grow(c)) {
                        lambda[c] = 0.0;
                        isFree[c] = 0;
                    }
            }
            // a pair freed and at once fixed at zero again made no progress: passed over until one does
            if (isFree[worst])
                std::fill(skip.begin(), skip.end(), 0);
            else
                skip[worst] = 1;
        }
        for (double& l : lambda)
            l = std::max(l, 0.0);
        return lambda;
    }

    // The Oseen wake V' at every bead from the bare forces q of the other fibres and every image
    // (chain.hydro.wake_velocity): the copies d0 + ka a + kb b + kc c of each source around its
    // nearest one d0 (y, then x, then z), |k| <= layers, inside the window, not the target's own
    // fibre at its reference-cell separation.
    void wakeVelocity(const FibreChainIntegrator& g, const std::vector<Vec3>& x, const std::vector<Vec3>& q,
                      std::vector<Vec3>& out) const {
        int n = (int) x.size(), layers = periodic ? g.wakeLayers : 0;
        double hx = windowNow[0] * (1 + WINDOW_SLACK), hy = windowNow[1] * (1 + WINDOW_SLACK),
               hz = windowNow[2] * (1 + WINDOW_SLACK);
        double lx = box[0], ly = box[1], lz = box[2];
        double scale = -g.wakeSign / (8 * M_PI * eta);
        std::atomic<bool> coincident(false);
        auto rows = [&](int first, int last) {
            for (int i = first; i < last; i++) {
                Vec3 sum;
                for (int j = 0; j < n; j++) {
                    bool own = (i / ne == j / ne);
                    if (own && !periodic)
                        continue;
                    Vec3 d0 = x[i] - x[j];
                    double nx = 0, ny = 0, nz = 0;
                    if (periodic) {
                        ny = nearest(d0[1], ly);
                        d0[0] -= ny * delta;
                        d0[1] -= ny * ly;
                        nx = nearest(d0[0], lx);
                        d0[0] -= nx * lx;
                        nz = nearest(d0[2], lz);
                        d0[2] -= nz * lz;
                    }
                    const Vec3& f = q[j];
                    int b0, b1, c0, c1;
                    span(d0[1], ly, hy, layers, b0, b1);
                    span(d0[2], lz, hz, layers, c0, c1);
                    for (int kb = b0; kb <= b1; kb++) {
                        double Y = d0[1] + kb * ly;
                        if (std::abs(Y) > hy)
                            continue;
                        int a0, a1;
                        span(d0[0] + kb * delta, lx, hx, layers, a0, a1);
                        for (int ka = a0; ka <= a1; ka++) {
                            double X = d0[0] + ka * lx + kb * delta;
                            if (std::abs(X) > hx)
                                continue;
                            for (int kc = c0; kc <= c1; kc++) {
                                double Z = d0[2] + kc * lz;
                                if (std::abs(Z) > hz)
                                    continue;
                                if (own && ka == nx && kb == ny && kc == nz)
                                    continue;
                                double r2 = X * X + Y * Y + Z * Z;
                                if (r2 == 0) {
                                    coincident = true;   // reported after the threads join
                                    continue;
                                }
                                double w = 1.0 / std::sqrt(r2);
                                double proj = (X * f[0] + Y * f[1] + Z * f[2]) * w * w * w;
                                sum += f * w + Vec3(X, Y, Z) * proj;
                            }
                        }
                    }
                }
                out[i] = sum * scale;
            }
        };
        if (!pool)
            rows(0, n);
        else {
            pool->execute([&](ThreadPool&, int k) { rows((int) ((long long) n * k / threads),
                                                         (int) ((long long) n * (k + 1) / threads)); });
            pool->waitForThreads();
        }
        if (coincident)
            throw OpenMMException("FibreChainIntegrator: coincident beads (the Oseen tensor is singular)");
    }

    // The lattice indices k in [-layers, layers] whose copies u + k length may lie within the
    // window's half-width h (one index of slack each way; the exact test stays in the loop).
    static void span(double u, double length, double h, int layers, int& lo, int& hi) {
        if (layers == 0 || !std::isfinite(h)) {
            lo = -layers;
            hi = layers;
            return;
        }
        lo = std::max(-layers, (int) std::floor((-h - u) / length) - 1);
        hi = std::min(layers, (int) std::ceil((h - u) / length) + 1);
    }

    // Fibres whose centre left the cell shift by a lattice vector s, whole; the image moves at
    // v + K s: across y of a Lees-Edwards cell -rate L_y along x, in a deforming cell K s.
    void reenter(const FibreChainIntegrator& g, std::vector<Vec3>& x, std::vector<Vec3>& v, std::vector<Vec3>& com) const {
        double lx = box[0], ly = box[1], lz = box[2], t = deforming ? 0.0 : tilt(g, g.shear);
        for (int f = 0; f < nf; f++) {
            double ny = std::floor(com[f][1] / ly), nz = std::floor(com[f][2] / lz);
            Vec3 shift(-ny * t, -ny * ly, -nz * lz);
            double nx = std::floor((com[f][0] + shift[0]) / lx);
            shift[0] -= nx * lx;
            if (shift[0] == 0 && shift[1] == 0 && shift[2] == 0)
                continue;
            com[f] += shift;
            Vec3 jump = times(gradientNow, shift);
            for (int b = 0; b < ne; b++) {
                x[f * ne + b] += shift;
                if (deforming)
                    v[f * ne + b] += jump;
                else
                    v[f * ne + b][0] -= ny * rate * ly;
            }
        }
    }

    int nf, ne, threads;
    std::unique_ptr<ThreadPool> pool;
    double a, eta, zeta, shear, rate, delta, cachedRate, cachedDt;
    bool periodic, deforming;
    double box[3], windowNow[3];
    Mat3 gradientNow;
    Mat3 propagator, fix;
    bool affineFix = false;
    std::vector<Vec3> xOld;
};

} // namespace

KernelImpl* createReferenceFibreChainKernel(std::string name, const Platform& platform) {
    return new ReferenceIntegrateFibreChainStepKernel(name, platform);
}
