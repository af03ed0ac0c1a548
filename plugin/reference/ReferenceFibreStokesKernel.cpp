// Reference and CPU platform kernel for FibreStokesIntegrator: the step as plain compiled loops
// over subunits and bonds, threaded on the CPU platform above a size where threads pay.
#include "FibreKernels.h"
#include "FibreLubricationForce.h"
#include "openmm/OpenMMException.h"
#include "openmm/HarmonicBondForce.h"
#include "openmm/CustomCompoundBondForce.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/SplineFitter.h"
#include "openmm/internal/ThreadPool.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/reference/ReferenceForce.h"
#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {

struct Bond { int i, j; double d, k; };
struct Joint { int i, j, k; double kb, theta0; };

// A bicubic spline component as OpenMM's Continuous2DFunction evaluates it (0 outside its grid).
struct FieldSpline {
    std::vector<double> x, y, values;
    std::vector<std::vector<double> > c;
    void build(int nx, int ny, double xmin, double xmax, double ymin, double ymax, const std::vector<double>& v) {
        x.resize(nx);
        y.resize(ny);
        for (int i = 0; i < nx; i++)
            x[i] = xmin + i * (xmax - xmin) / (nx - 1);
        for (int j = 0; j < ny; j++)
            y[j] = ymin + j * (ymax - ymin) / (ny - 1);
        values = v;
        SplineFitter::create2DNaturalSpline(x, y, values, c);
    }
    double operator()(double u, double v) const {
        if (u < x.front() || u > x.back() || v < y.front() || v > y.back())
            return 0.0;
        return SplineFitter::evaluate2DSpline(x, y, values, c, u, v);
    }
};

class ReferenceIntegrateFibreStokesStepKernel : public IntegrateFibreStokesStepKernel {
public:
    ReferenceIntegrateFibreStokesStepKernel(std::string name, const Platform& platform)
        : IntegrateFibreStokesStepKernel(name, platform) {}

    void initialize(const System& system, const FibreStokesIntegrator& integrator, ContextImpl& context) override {
        n = system.getNumParticles();
        mobility.resize(n);
        mass.resize(n);
        double eta = integrator.getViscosity();
        for (int i = 0; i < n; i++) {
            mobility[i] = 1.0 / (6 * M_PI * eta * integrator.getParticleRadius(i));
            mass[i] = system.getParticleMass(i);
        }
        scheme = integrator.getScheme();
        if (scheme == FibreStokesIntegrator::Exponential)
            for (int i = 0; i < n; i++)
                if (!(mass[i] > 0))
                    throw OpenMMException("FibreStokesIntegrator: the exponential scheme needs every subunit's mass > 0");
        gradient = integrator.getFlowGradient();
        field = integrator.usesField();
        if (field) {
            int nx, ny;
            double xmin, xmax, ymin, ymax;
            std::vector<double> ux, uy;
            integrator.getField(nx, ny, xmin, xmax, ymin, ymax, ux, uy, wrapX0, wrapX1);
            splineX.build(nx, ny, xmin, xmax, ymin, ymax, ux);
            splineY.build(nx, ny, xmin, xmax, ymin, ymax, uy);
        }
        lubricationGroup = integrator.getLubricationGroup();
        wakeGroup = integrator.getWakeGroup();
        wakeSign = integrator.getWakeSign();
        if (lubricationGroup >= 0 && scheme == FibreStokesIntegrator::Exponential) {
            // The force's solve takes one weight: every subunit must relax at the same rate m / zeta.
            relaxTau = mass[0] * mobility[0];
            for (int i = 1; i < n; i++)
                if (std::abs(mass[i] * mobility[i] - relaxTau) > 1e-12 * relaxTau)
                    throw OpenMMException("FibreStokesIntegrator: lubrication with the exponential scheme needs one "
                                          "relaxation time m / zeta for every subunit");
        }
        // Which forces the step computes itself: a group whose forces are all the package's bonds
        // and bending joints; every other group but the interactions' is computed by OpenMM.
        std::vector<int> recognised(32, 0), other(32, 0);
        for (int k = 0; k < system.getNumForces(); k++) {
            const Force& f = system.getForce(k);
            int g = f.getForceGroup();
            if (g == lubricationGroup || g == wakeGroup)
                continue;
            (recognises(f) ? recognised : other)[g]++;
        }
        conservativeGroups = 0;
        fusedForces = 0;
        for (int g = 0; g < 32; g++) {
            bool fuseGroup = integrator.getFuseBondedForces() && recognised[g] > 0 && other[g] == 0;
            if (fuseGroup)
                fusedForces += recognised[g];
            else if (recognised[g] + other[g] > 0)
                conservativeGroups |= 1 << g;
        }
        for (int k = 0; k < system.getNumForces(); k++) {
            const Force& f = system.getForce(k);
            int g = f.getForceGroup();
            if (g == lubricationGroup || g == wakeGroup || (conservativeGroups & (1 << g)))
                continue;
            collect(f);
        }
        // Threads: the CPU platform's, for runs large enough to gain from them.
        int wanted = 1;
        if (context.getPlatform().getName() == "CPU") {
            wanted = integrator.getThreads();
            if (wanted == 0)
                wanted = std::stoi(context.getPlatform().getPropertyValue(context.getOwner(), "Threads"));
            if (n < integrator.getThreadingThreshold())
                wanted = 1;
        }
        if (wanted > 1)
            pool.reset(new ThreadPool(wanted));
        numThreads = wanted;
        buffers.assign(numThreads, std::vector<Vec3>(n));
        forces.resize(n);
        flowAt.resize(n);
        wakeVelocity.assign(n, Vec3());
        start.resize(n);
        k1.resize(n);
        rhs.resize(n);
        keep.resize(n);
    }

    void execute(ContextImpl& context, FibreStokesIntegrator& integrator) override {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        std::vector<Vec3>& x = *data->positions;
        std::vector<Vec3>& v = *data->velocities;
        double rate = integrator.getRate();
        double dt = integrator.getStepSize();
        if (wakeGroup >= 0)
            computeWakeVelocity(context, integrator, x, v);
        if (lubricationGroup >= 0) {
            if (!field)
                context.setParameter(FibreLubricationForce::FlowRate(), rate);
            context.setParameter(FibreLubricationForce::Elapsed(), 0.0);
        }
        if (scheme == FibreStokesIntegrator::Euler) {
            velocity(context, x, v, rate, 1.0);
            storeWakeStrengths(integrator, v);
            parallel([&](int b, int e, int) {
                for (int i = b; i < e; i++)
                    x[i] += v[i] * dt;
            });
        }
        else if (scheme == FibreStokesIntegrator::Heun) {
            start = x;
            velocity(context, x, v, rate, 1.0);
            k1 = v;
            storeWakeStrengths(integrator, k1);
            parallel([&](int b, int e, int) {
                for (int i = b; i < e; i++)
                    x[i] = start[i] + k1[i] * dt;
            });
            if (lubricationGroup >= 0)
                context.setParameter(FibreLubricationForce::Elapsed(), dt);
            velocity(context, x, v, rate, 1.0);
            parallel([&](int b, int e, int) {
                for (int i = b; i < e; i++) {
                    v[i] = (k1[i] + v[i]) * 0.5;
                    x[i] = start[i] + v[i] * dt;
                }
            });
            if (lubricationGroup >= 0)
                context.setParameter(FibreLubricationForce::Elapsed(), 0.0);
        }
        else {
            // v' = w + (v - w) E, E = exp(-dt / (m mobility)), w = u + f mobility; with lubrication the
            // force is taken at v' (a solve with weights (1 - E) mobility).
            conservativeForces(context, x);
            flow(x, rate);
            parallel([&](int b, int e, int) {
                for (int i = b; i < e; i++) {
                    Vec3 w = flowAt[i] + forces[i] * mobility[i];
                    double E = std::exp(-dt / (mass[i] * mobility[i]));
                    rhs[i] = w + (v[i] - w) * E;
                }
            });
            if (lubricationGroup >= 0)
                solve(context, x, v, 1 - std::exp(-dt / relaxTau));
            else
                v = rhs;
            storeWakeStrengths(integrator, v);
            parallel([&](int b, int e, int) {
                for (int i = b; i < e; i++)
                    x[i] += v[i] * dt;
            });
        }
        integrator.completeStep(context, dt);
        data->time += dt;
        data->stepCount++;
    }

    double computeKineticEnergy(ContextImpl& context, const FibreStokesIntegrator& integrator) override {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& v = *data->velocities;
        double e = 0;
        for (int i = 0; i < n; i++)
            e += 0.5 * mass[i] * v[i].dot(v[i]);
        return e;
    }
    int getNumFusedForces() const override { return fusedForces; }
    int getNumThreadsUsed() const override { return numThreads; }

private:
    static bool recognises(const Force& f) {
        if (dynamic_cast<const HarmonicBondForce*>(&f) != nullptr)
            return true;
        const CustomCompoundBondForce* c = dynamic_cast<const CustomCompoundBondForce*>(&f);
        if (c == nullptr || c->getNumParticlesPerBond() != 3 || c->getNumGlobalParameters() != 0 ||
            c->getNumTabulatedFunctions() != 0 || c->getNumEnergyParameterDerivatives() != 0)
            return false;
        const std::string& e = c->getEnergyFunction();
        if (e == FibreStokesIntegrator::StraightJointExpression())
            return c->getNumPerBondParameters() == 1 && c->getPerBondParameterName(0) == "kb";
        if (e == FibreStokesIntegrator::BentJointExpression())
            return c->getNumPerBondParameters() == 2 && c->getPerBondParameterName(0) == "kb" &&
                   c->getPerBondParameterName(1) == "theta0";
        return false;
    }

    void collect(const Force& f) {
        if (const HarmonicBondForce* h = dynamic_cast<const HarmonicBondForce*>(&f)) {
            periodicBonds = periodicBonds || h->usesPeriodicBoundaryConditions();
            for (int b = 0; b < h->getNumBonds(); b++) {
                Bond q;
                h->getBondParameters(b, q.i, q.j, q.d, q.k);
                bonds.push_back(q);
            }
            return;
        }
        const CustomCompoundBondForce& c = dynamic_cast<const CustomCompoundBondForce&>(f);
        periodicBonds = periodicBonds || c.usesPeriodicBoundaryConditions();
        bool straight = c.getEnergyFunction() == FibreStokesIntegrator::StraightJointExpression();
        std::vector<int> p;
        std::vector<double> params;
        for (int b = 0; b < c.getNumBonds(); b++) {
            c.getBondParameters(b, p, params);
            Joint q{p[0], p[1], p[2], params[0], straight ? M_PI : params[1]};
            (straight ? straightJoints : bentJoints).push_back(q);
        }
    }

    template <class F>
    void parallel(F body) {
        if (!pool) {
            body(0, n, 0);
            return;
        }
        int t = numThreads;
        pool->execute([&](ThreadPool&, int k) { body((int) ((long long) n * k / t), (int) ((long long) n * (k + 1) / t), k); });
        pool->waitForThreads();
    }

    // r_j - r_i, the nearest image in a periodic System.
    inline Vec3 delta(const Vec3& xi, const Vec3& xj, const Vec3* box) const {
        Vec3 d = xj - xi;
        if (periodicBonds) {
            d -= box[2] * std::round(d[2] / box[2][2]);
            d -= box[1] * std::round(d[1] / box[1][1]);
            d -= box[0] * std::round(d[0] / box[0][0]);
        }
        return d;
    }

    // The package's bonds and joints (forces.py): U = k (r - d)^2 / 2; straight joints
    // U = kb (1 + cos theta); bent joints U = kb (theta - theta0)^2 / 2, theta the angle at j.
    void fusedForcesInto(std::vector<Vec3>& f, const std::vector<Vec3>& x, const Vec3* box, size_t b0, size_t b1,
                         size_t s0, size_t s1, size_t t0, size_t t1) const {
        for (size_t b = b0; b < b1; b++) {
            const Bond& q = bonds[b];
            Vec3 d = delta(x[q.i], x[q.j], box);
            double r = std::sqrt(d.dot(d));
            Vec3 g = d * (q.k * (r - q.d) / r);
            f[q.i] += g;
            f[q.j] -= g;
        }
        for (size_t s = s0; s < s1; s++)
            joint(straightJoints[s], true, f, x, box);
        for (size_t s = t0; s < t1; s++)
            joint(bentJoints[s], false, f, x, box);
    }

    inline void joint(const Joint& q, bool straight, std::vector<Vec3>& f, const std::vector<Vec3>& x, const Vec3* box) const {
        Vec3 u = delta(x[q.j], x[q.i], box), w = delta(x[q.j], x[q.k], box);
        double uu = u.dot(u), ww = w.dot(w);
        double lu = std::sqrt(uu), lw = std::sqrt(ww);
        double c = u.dot(w) / (lu * lw);
        // dU/dc: straight kb; bent kb (theta - theta0) dtheta/dc, dtheta/dc = -1 / sin(theta)
        double dUdc;
        if (straight)
            dUdc = q.kb;
        else {
            Vec3 n = u.cross(w);
            double theta = std::atan2(std::sqrt(n.dot(n)), u.dot(w));
            double s = std::sin(theta);
            dUdc = s > 0 ? -q.kb * (theta - q.theta0) / s : 0.0;
        }
        Vec3 dcdu = w / (lu * lw) - u * (c / uu);
        Vec3 dcdw = u / (lu * lw) - w * (c / ww);
        Vec3 fi = dcdu * (-dUdc), fk = dcdw * (-dUdc);
        f[q.i] += fi;
        f[q.k] += fk;
        f[q.j] -= fi + fk;
    }

    // forces := the conservative forces at x (fused ones here, the rest by OpenMM).
    void conservativeForces(ContextImpl& context, const std::vector<Vec3>& x) {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        if (conservativeGroups != 0) {
            context.calcForcesAndEnergy(true, false, conservativeGroups);
            forces = *data->forces;
        }
        else
            std::fill(forces.begin(), forces.end(), Vec3());
        if (fusedForces == 0)
            return;
        const Vec3* box = data->periodicBoxVectors;
        if (!pool) {
            fusedForcesInto(forces, x, box, 0, bonds.size(), 0, straightJoints.size(), 0, bentJoints.size());
            return;
        }
        int t = numThreads;
        pool->execute([&](ThreadPool&, int k) {
            std::vector<Vec3>& buf = buffers[k];
            std::fill(buf.begin(), buf.end(), Vec3());
            auto part = [&](size_t m, int k) { return m * k / t; };
            fusedForcesInto(buf, x, box, part(bonds.size(), k), part(bonds.size(), k + 1), part(straightJoints.size(), k),
                            part(straightJoints.size(), k + 1), part(bentJoints.size(), k), part(bentJoints.size(), k + 1));
        });
        pool->waitForThreads();
        parallel([&](int b, int e, int) {
            for (int i = b; i < e; i++)
                for (int k = 0; k < t; k++)
                    forces[i] += buffers[k][i];
        });
    }

    // rate K_hat r, a linear flow's velocity (as the CustomIntegrator's expression forms it)
    inline Vec3 linearFlow(const Vec3& r, double rate) const {
        const std::vector<double>& K = gradient;
        return Vec3(rate * (K[0] * r[0] + K[1] * r[1] + K[2] * r[2]), rate * (K[3] * r[0] + K[4] * r[1] + K[5] * r[2]),
                    rate * (K[6] * r[0] + K[7] * r[1] + K[8] * r[2]));
    }

    // flowAt := the imposed flow at x plus the wake, rate u_hat(x) + wake.
    void flow(const std::vector<Vec3>& x, double rate) {
        bool wake = wakeGroup >= 0;
        parallel([&](int b, int e, int) {
            for (int i = b; i < e; i++) {
                const Vec3& r = x[i];
                Vec3 u;
                if (field) {
                    double px = r[0];
                    if (wrapX1 > wrapX0) {
                        double L = wrapX1 - wrapX0;
                        px = wrapX0 + (r[0] - wrapX0) - L * std::floor((r[0] - wrapX0) / L);
                    }
                    u = Vec3(rate * splineX(px, r[1]), rate * splineY(px, r[1]), 0);
                }
                else
                    u = linearFlow(r, rate);
                flowAt[i] = wake ? u + wakeVelocity[i] : u;
            }
        });
    }

    // v := the free-draining velocity u + f mobility at x, or with lubrication the coupled solution.
    void velocity(ContextImpl& context, const std::vector<Vec3>& x, std::vector<Vec3>& v, double rate, double weight) {
        conservativeForces(context, x);
        flow(x, rate);
        parallel([&](int b, int e, int) {
            for (int i = b; i < e; i++)
                rhs[i] = flowAt[i] + forces[i] * mobility[i];
        });
        if (lubricationGroup >= 0)
            solve(context, x, v, weight);
        else
            v = rhs;
    }

    // v := rhs + alpha mobility F_lub, F_lub from the force's solve mode (it reads the free velocity
    // rhs, relative to a linear flow, and returns the force at the coupled solution).
    void solve(ContextImpl& context, const std::vector<Vec3>& x, std::vector<Vec3>& v, double alpha) {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        double rate = context.getParameter(FibreLubricationForce::FlowRate());
        for (int i = 0; i < n; i++)
            v[i] = field ? rhs[i] : rhs[i] - linearFlow(x[i], rate);
        context.setParameter(FibreLubricationForce::Weight(), alpha);
        context.calcForcesAndEnergy(true, false, 1 << lubricationGroup);
        const std::vector<Vec3>& f = *data->forces;
        for (int i = 0; i < n; i++)
            v[i] = rhs[i] + f[i] * (alpha * mobility[i]);
    }

    // wakeVelocity := the Oseen wake of the last step's point forces (the force reads them from the
    // velocities, which are put back after).
    void computeWakeVelocity(ContextImpl& context, FibreStokesIntegrator& integrator, const std::vector<Vec3>& x,
                             std::vector<Vec3>& v) {
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        keep = v;
        v = integrator.wakeStrengths;
        context.calcForcesAndEnergy(true, false, 1 << wakeGroup);
        const std::vector<Vec3>& f = *data->forces;
        for (int i = 0; i < n; i++)
            wakeVelocity[i] = f[i] * mobility[i];
        v = keep;
    }

    // The next step's wake sources: q = sign (velocity - flow - wake) / mobility.
    void storeWakeStrengths(FibreStokesIntegrator& integrator, const std::vector<Vec3>& vel) {
        if (wakeGroup < 0)
            return;
        std::vector<Vec3>& q = integrator.wakeStrengths;
        for (int i = 0; i < n; i++)
            q[i] = (vel[i] - flowAt[i]) * (wakeSign / mobility[i]);
    }

    int n = 0, scheme = 0, lubricationGroup = -1, wakeGroup = -1, conservativeGroups = 0, fusedForces = 0, numThreads = 1;
    double wakeSign = 1, relaxTau = 0, wrapX0 = 0, wrapX1 = 0;
    bool field = false, periodicBonds = false;
    std::vector<double> mobility, mass, gradient;
    FieldSpline splineX, splineY;
    std::vector<Bond> bonds;
    std::vector<Joint> straightJoints, bentJoints;
    std::unique_ptr<ThreadPool> pool;
    std::vector<std::vector<Vec3> > buffers;
    std::vector<Vec3> forces, flowAt, wakeVelocity, start, k1, rhs, keep;
};

} // namespace

KernelImpl* createReferenceFibreStokesKernel(std::string name, const Platform& platform) {
    return new ReferenceIntegrateFibreStokesStepKernel(name, platform);
}
