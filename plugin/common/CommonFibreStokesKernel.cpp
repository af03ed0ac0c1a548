// Common-compute kernel (OpenCL; the same source serves CUDA) for FibreStokesIntegrator: the step
// of ReferenceFibreStokesKernel.cpp as device kernels over subunits. OpenMM computes the bonded
// forces in its own device kernels (no fusion is needed there), the wake through this plugin's
// FibreWakeForce kernel.
//
// Positions stay as the step moved them: the kernel never asks OpenMM to reorder atoms, which
// would also translate particles by box vectors (ComputeContext::reorderAtoms). A linear flow
// K.x then sees the same unwrapped positions as on Reference and CPU, so the velocity of an
// inertial subunit stays consistent with its position in a Lees-Edwards cell, and getState's
// positions are the positions the flow was evaluated at.
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/SplineFitter.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeKernel.h"
#include "openmm/common/ComputeProgram.h"
#include "openmm/common/ComputeVectorTypes.h"
#include "openmm/common/ContextSelector.h"
#include <cmath>
#include <map>
#include <sstream>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {

// Arrays indexed by the original particle order (mobility, the wake's sources) are read through
// atomIndex, so they stay valid should OpenMM ever reorder; the rest are per step.
const char* stokesSource = R"(
inline mixed4 fibrePosition(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection, int i) {
    real4 p = posq[i];
#ifdef USE_MIXED_PRECISION
    real4 c = posqCorrection[i];
    return make_mixed4(p.x + (mixed) c.x, p.y + (mixed) c.y, p.z + (mixed) c.z, p.w);
#else
    return make_mixed4(p.x, p.y, p.z, p.w);
#endif
}

inline void fibreStorePosition(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, int i, mixed4 p) {
#ifdef USE_MIXED_PRECISION
    posq[i] = make_real4((real) p.x, (real) p.y, (real) p.z, (real) p.w);
    posqCorrection[i] = make_real4(p.x - (real) p.x, p.y - (real) p.y, p.z - (real) p.z, 0);
#else
    posq[i] = make_real4(p.x, p.y, p.z, p.w);
#endif
}

#if FIELD
// One component of the bicubic spline as SplineFitter::evaluate2DSpline forms it (0 outside).
inline mixed fibreSpline(GLOBAL const mixed* RESTRICT gx, GLOBAL const mixed* RESTRICT gy,
                         GLOBAL const mixed* RESTRICT coeff, mixed u, mixed v) {
    if (u < gx[0] || u > gx[NX - 1] || v < gy[0] || v > gy[NY - 1])
        return 0;
    int lx = 0, ux = NX - 1;
    while (ux - lx > 1) {
        int m = (ux + lx)/2;
        if (gx[m] > u)
            ux = m;
        else
            lx = m;
    }
    int ly = 0, uy = NY - 1;
    while (uy - ly > 1) {
        int m = (uy + ly)/2;
        if (gy[m] > v)
            uy = m;
        else
            ly = m;
    }
    mixed da = (u - gx[lx])/(gx[ux] - gx[lx]);
    mixed db = (v - gy[ly])/(gy[uy] - gy[ly]);
    GLOBAL const mixed* c = coeff + 16*(lx + (NX - 1)*ly);
    mixed value = 0;
    for (int i = 3; i >= 0; i--)
        value = da*value + ((c[i*4 + 3]*db + c[i*4 + 2])*db + c[i*4 + 1])*db + c[i*4];
    return value;
}
#endif

// flowAt = rate u_hat(x) + wake; rhs = flowAt + F mobility (the free-draining velocity).
KERNEL void fibreFlow(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection,
        GLOBAL const int* RESTRICT atomIndex, GLOBAL const mixed* RESTRICT mobility, GLOBAL const mm_long* RESTRICT force,
        GLOBAL const mixed4* RESTRICT wakeVel, GLOBAL mixed4* RESTRICT flowAt, GLOBAL mixed4* RESTRICT rhs,
        GLOBAL const mixed* RESTRICT gx, GLOBAL const mixed* RESTRICT gy, GLOBAL const mixed* RESTRICT cx,
        GLOBAL const mixed* RESTRICT cy, mixed rate) {
    const mixed scale = 1/(mixed) 0x100000000;
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 r = fibrePosition(posq, posqCorrection, i);
        mixed ux, uy, uz;
#if FIELD
        mixed px = r.x;
#if WRAP
        px = X0 + (r.x - X0) - (X1 - X0)*floor((r.x - X0)/(X1 - X0));
#endif
        ux = rate*fibreSpline(gx, gy, cx, px, r.y);
        uy = rate*fibreSpline(gx, gy, cy, px, r.y);
        uz = 0;
#else
        ux = rate*(K0*r.x + K1*r.y + K2*r.z);
        uy = rate*(K3*r.x + K4*r.y + K5*r.z);
        uz = rate*(K6*r.x + K7*r.y + K8*r.z);
#endif
#if WAKE
        mixed4 w = wakeVel[i];
        ux += w.x;
        uy += w.y;
        uz += w.z;
#endif
        mixed mob = mobility[atomIndex[i]];
        flowAt[i] = make_mixed4(ux, uy, uz, 0);
        rhs[i] = make_mixed4(ux + scale*force[i]*mob, uy + scale*force[i + PADDED_NUM_ATOMS]*mob,
                             uz + scale*force[i + 2*PADDED_NUM_ATOMS]*mob, 0);
    }
}

// One update of velocities and positions. mode 0: Euler; 1, 2: Heun's predictor and corrector;
// 3: the exponential drag relaxation v' = w + (v - w) exp(-dt / (m mobility)), w = rhs. The
// wake's next sources q = sign (v - flow - wake) / mobility are kept from the velocity the
// positions move by (Heun: the predictor's).
KERNEL void fibreAdvance(int mode, mixed dt, GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection,
        GLOBAL mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex, GLOBAL const mixed* RESTRICT mobility,
        GLOBAL const mixed4* RESTRICT flowAt, GLOBAL const mixed4* RESTRICT rhs, GLOBAL mixed4* RESTRICT start,
        GLOBAL mixed4* RESTRICT k1, GLOBAL mixed4* RESTRICT wakeQ) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 r = fibrePosition(posq, posqCorrection, i);
        mixed4 vm = velm[i];
        mixed4 f = rhs[i];
        mixed4 v;
        if (mode == 0 || mode == 1)
            v = f;
        else if (mode == 2) {
            mixed4 a = k1[i];
            v = make_mixed4((a.x + f.x)*(mixed) 0.5, (a.y + f.y)*(mixed) 0.5, (a.z + f.z)*(mixed) 0.5, 0);
        }
        else {
            mixed E = exp(-dt*vm.w/mobility[atomIndex[i]]);
            v = make_mixed4(f.x + (vm.x - f.x)*E, f.y + (vm.y - f.y)*E, f.z + (vm.z - f.z)*E, 0);
        }
        if (mode == 1) {
            start[i] = r;
            k1[i] = f;
        }
        if (mode == 2)
            r = start[i];
        r.x += v.x*dt;
        r.y += v.y*dt;
        r.z += v.z*dt;
        fibreStorePosition(posq, posqCorrection, i, r);
        velm[i] = make_mixed4(v.x, v.y, v.z, vm.w);
#if WAKE
        if (mode != 2) {
            mixed4 u = flowAt[i];
            mixed s = WAKE_SIGN/mobility[atomIndex[i]];
            wakeQ[atomIndex[i]] = make_mixed4((v.x - u.x)*s, (v.y - u.y)*s, (v.z - u.z)*s, 0);
        }
#endif
    }
}

// The wake force reads its sources from the velocities: swap them in, and back.
KERNEL void fibreWakeIn(GLOBAL mixed4* RESTRICT velm, GLOBAL mixed4* RESTRICT saved, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed4* RESTRICT wakeQ) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 vm = velm[i];
        mixed4 q = wakeQ[atomIndex[i]];
        saved[i] = vm;
        velm[i] = make_mixed4(q.x, q.y, q.z, vm.w);
    }
}

KERNEL void fibreWakeOut(GLOBAL mixed4* RESTRICT velm, GLOBAL const mixed4* RESTRICT saved, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed* RESTRICT mobility, GLOBAL const mm_long* RESTRICT force, GLOBAL mixed4* RESTRICT wakeVel) {
    const mixed scale = 1/(mixed) 0x100000000;
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed mob = mobility[atomIndex[i]]*scale;
        wakeVel[i] = make_mixed4(force[i]*mob, force[i + PADDED_NUM_ATOMS]*mob, force[i + 2*PADDED_NUM_ATOMS]*mob, 0);
        velm[i] = saved[i];
    }
}
)";

std::string literal(double value) {
    std::stringstream s;
    s.precision(17);
    s << "((mixed) " << std::scientific << value << ")";
    return s.str();
}

class CommonIntegrateFibreStokesStepKernel : public IntegrateFibreStokesStepKernel {
public:
    CommonIntegrateFibreStokesStepKernel(std::string name, const Platform& platform, ComputeContext& cc)
        : IntegrateFibreStokesStepKernel(name, platform), cc(cc) {}

    void initialize(const System& system, const FibreStokesIntegrator& integrator, ContextImpl& context) override {
        if (integrator.getLubricationGroup() >= 0)
            throw OpenMMException("FibreStokesIntegrator: lubrication runs on the Reference and CPU platforms only (the "
                                  "force's solve mode); on OpenCL/CUDA the CustomIntegrator solves it");
        cc.initializeContexts();   // as OpenMM's own integrators: the device arrays exist from here
        ContextSelector selector(cc);
        int n = system.getNumParticles();
        scheme = integrator.getScheme();
        wakeGroup = integrator.getWakeGroup();
        bool mixedDouble = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
        int elem = mixedDouble ? sizeof(double) : sizeof(float);
        std::vector<double> mob(n);
        for (int i = 0; i < n; i++) {
            mob[i] = 1.0 / (6 * M_PI * integrator.getViscosity() * integrator.getParticleRadius(i));
            if (scheme == FibreStokesIntegrator::Exponential && !(system.getParticleMass(i) > 0))
                throw OpenMMException("FibreStokesIntegrator: the exponential scheme needs every subunit's mass > 0");
        }
        mobility.initialize(cc, n, elem, "fibreMobility");
        uploadReals(mobility, mob, mixedDouble);
        int padded = cc.getPaddedNumAtoms();
        for (ComputeArray* a : {&flowAt, &rhs, &start, &k1, &wakeVel, &saved})
            a->initialize(cc, padded, 4 * elem, "fibreStokesWork");
        wakeQ.initialize(cc, n, 4 * elem, "fibreWakeSources");
        cc.clearBuffer(wakeVel);
        cc.clearBuffer(wakeQ);
        std::map<std::string, std::string> defines;
        defines["NUM_ATOMS"] = cc.intToString(n);
        defines["PADDED_NUM_ATOMS"] = cc.intToString(padded);
        const std::vector<double>& K = integrator.getFlowGradient();
        for (int k = 0; k < 9; k++)
            defines["K" + cc.intToString(k)] = literal(K[k]);
        bool field = integrator.usesField();
        defines["FIELD"] = field ? "1" : "0";
        defines["WAKE"] = wakeGroup >= 0 ? "1" : "0";
        defines["WAKE_SIGN"] = literal(integrator.getWakeSign());
        if (field) {
            int nx, ny;
            double xmin, xmax, ymin, ymax, x0, x1;
            std::vector<double> ux, uy;
            integrator.getField(nx, ny, xmin, xmax, ymin, ymax, ux, uy, x0, x1);
            std::vector<double> x(nx), y(ny);
            for (int i = 0; i < nx; i++)
                x[i] = xmin + i * (xmax - xmin) / (nx - 1);
            for (int j = 0; j < ny; j++)
                y[j] = ymin + j * (ymax - ymin) / (ny - 1);
            gridX.initialize(cc, nx, elem, "fibreFieldX");
            gridY.initialize(cc, ny, elem, "fibreFieldY");
            uploadReals(gridX, x, mixedDouble);
            uploadReals(gridY, y, mixedDouble);
            splineCoefficients(x, y, ux, coeffX, "fibreFieldUx", mixedDouble);
            splineCoefficients(x, y, uy, coeffY, "fibreFieldUy", mixedDouble);
            defines["NX"] = cc.intToString(nx);
            defines["NY"] = cc.intToString(ny);
            defines["WRAP"] = x1 > x0 ? "1" : "0";
            defines["X0"] = literal(x0);
            defines["X1"] = literal(x1);
        }
        ComputeProgram program = cc.compileProgram(stokesSource, defines);
        flowKernel = program->createKernel("fibreFlow");
        advanceKernel = program->createKernel("fibreAdvance");
        wakeInKernel = program->createKernel("fibreWakeIn");
        wakeOutKernel = program->createKernel("fibreWakeOut");
        ArrayInterface& correction = cc.getUseMixedPrecision() ? cc.getPosqCorrection() : cc.getPosq();
        ComputeArray& fx = field ? gridX : mobility;   // unread without a field
        ComputeArray& fy = field ? gridY : mobility;
        ComputeArray& cxa = field ? coeffX : mobility;
        ComputeArray& cya = field ? coeffY : mobility;
        flowKernel->addArg(cc.getPosq());
        flowKernel->addArg(correction);
        flowKernel->addArg(cc.getAtomIndexArray());
        flowKernel->addArg(mobility);
        flowKernel->addArg(cc.getLongForceBuffer());
        flowKernel->addArg(wakeVel);
        flowKernel->addArg(flowAt);
        flowKernel->addArg(rhs);
        flowKernel->addArg(fx);
        flowKernel->addArg(fy);
        flowKernel->addArg(cxa);
        flowKernel->addArg(cya);
        flowKernel->addArg();   // rate
        advanceKernel->addArg();   // mode
        advanceKernel->addArg();   // dt
        advanceKernel->addArg(cc.getPosq());
        advanceKernel->addArg(correction);
        advanceKernel->addArg(cc.getVelm());
        advanceKernel->addArg(cc.getAtomIndexArray());
        advanceKernel->addArg(mobility);
        advanceKernel->addArg(flowAt);
        advanceKernel->addArg(rhs);
        advanceKernel->addArg(start);
        advanceKernel->addArg(k1);
        advanceKernel->addArg(wakeQ);
        wakeInKernel->addArg(cc.getVelm());
        wakeInKernel->addArg(saved);
        wakeInKernel->addArg(cc.getAtomIndexArray());
        wakeInKernel->addArg(wakeQ);
        wakeOutKernel->addArg(cc.getVelm());
        wakeOutKernel->addArg(saved);
        wakeOutKernel->addArg(cc.getAtomIndexArray());
        wakeOutKernel->addArg(mobility);
        wakeOutKernel->addArg(cc.getLongForceBuffer());
        wakeOutKernel->addArg(wakeVel);
        conservativeGroups = 0;
        for (int k = 0; k < system.getNumForces(); k++) {
            int g = system.getForce(k).getForceGroup();
            if (g != wakeGroup)
                conservativeGroups |= 1 << g;
        }
        this->mixedDouble = mixedDouble;
        numAtoms = n;
    }

    void execute(ContextImpl& context, FibreStokesIntegrator& integrator) override {
        ContextSelector selector(cc);
        if (wakeStale) {
            uploadWake(integrator);
            wakeStale = false;
        }
        double rate = integrator.getRate();
        double dt = integrator.getStepSize();
        if (wakeGroup >= 0) {
            wakeInKernel->execute(numAtoms);
            context.calcForcesAndEnergy(true, false, 1 << wakeGroup);
            wakeOutKernel->execute(numAtoms);
        }
        setReal(flowKernel, 12, rate);
        setReal(advanceKernel, 1, dt);
        if (scheme == FibreStokesIntegrator::Heun) {
            velocity(context);
            advance(1);
            velocity(context);
            advance(2);
        }
        else {
            velocity(context);
            advance(scheme == FibreStokesIntegrator::Euler ? 0 : 3);
        }
        integrator.setStrain(integrator.getStrain() + dt * std::abs(rate));
        integrator.setShear(integrator.getShear() + dt * rate);
        if (integrator.usesLeesEdwardsCell()) {
            Vec3 a, b, c;
            integrator.cellBox(integrator.getShear(), a, b, c);
            context.setPeriodicBoxVectors(a, b, c);
        }
        cc.setTime(cc.getTime() + dt);
        cc.setStepCount(cc.getStepCount() + 1);
    }

    double computeKineticEnergy(ContextImpl& context, const FibreStokesIntegrator& integrator) override {
        ContextSelector selector(cc);
        std::vector<Vec3> v;
        context.getVelocities(v);
        double e = 0;
        const System& system = context.getSystem();
        for (int i = 0; i < (int) v.size(); i++)
            e += 0.5 * system.getParticleMass(i) * v[i].dot(v[i]);
        return e;
    }
    int getNumFusedForces() const override { return 0; }
    int getNumThreadsUsed() const override { return 1; }

    void syncWakeStrengths(ContextImpl& context, FibreStokesIntegrator& integrator, bool toHost) override {
        if (wakeGroup < 0)
            return;
        if (!toHost) {
            wakeStale = true;   // uploaded at the next step, inside its ContextSelector
            return;
        }
        ContextSelector selector(cc);
        std::vector<Vec3>& q = integrator.wakeStrengths;
        q.resize(numAtoms);
        if (mixedDouble) {
            std::vector<mm_double4> h;
            wakeQ.download(h);
            for (int i = 0; i < numAtoms; i++)
                q[i] = Vec3(h[i].x, h[i].y, h[i].z);
        }
        else {
            std::vector<mm_float4> h;
            wakeQ.download(h);
            for (int i = 0; i < numAtoms; i++)
                q[i] = Vec3(h[i].x, h[i].y, h[i].z);
        }
    }

private:
    void uploadReals(ComputeArray& array, const std::vector<double>& values, bool asDouble) {
        if (asDouble)
            array.upload(values);
        else {
            std::vector<float> f(values.begin(), values.end());
            array.upload(f);
        }
    }

    void splineCoefficients(const std::vector<double>& x, const std::vector<double>& y, const std::vector<double>& values,
                            ComputeArray& array, const std::string& name, bool asDouble) {
        std::vector<std::vector<double> > c;
        SplineFitter::create2DNaturalSpline(x, y, values, c);
        std::vector<double> flat;
        for (const std::vector<double>& cell : c)
            flat.insert(flat.end(), cell.begin(), cell.end());
        array.initialize(cc, flat.size(), asDouble ? sizeof(double) : sizeof(float), name);
        uploadReals(array, flat, asDouble);
    }

    void uploadWake(const FibreStokesIntegrator& integrator) {
        const std::vector<Vec3>& q = integrator.wakeStrengths;
        if ((int) q.size() != numAtoms)
            return;
        if (mixedDouble) {
            std::vector<mm_double4> h(numAtoms);
            for (int i = 0; i < numAtoms; i++)
                h[i] = mm_double4(q[i][0], q[i][1], q[i][2], 0);
            wakeQ.upload(h);
        }
        else {
            std::vector<mm_float4> h(numAtoms);
            for (int i = 0; i < numAtoms; i++)
                h[i] = mm_float4((float) q[i][0], (float) q[i][1], (float) q[i][2], 0);
            wakeQ.upload(h);
        }
    }

    void setReal(ComputeKernel& kernel, int index, double value) {
        if (mixedDouble)
            kernel->setArg(index, value);
        else
            kernel->setArg(index, (float) value);
    }

    // flowAt, rhs at the current positions (OpenMM's forces, then the flow kernel).
    void velocity(ContextImpl& context) {
        context.calcForcesAndEnergy(true, false, conservativeGroups);
        flowKernel->execute(numAtoms);
    }

    void advance(int mode) {
        advanceKernel->setArg(0, mode);
        advanceKernel->execute(numAtoms);
    }

    ComputeContext& cc;
    ComputeArray mobility, flowAt, rhs, start, k1, wakeVel, saved, wakeQ, gridX, gridY, coeffX, coeffY;
    ComputeKernel flowKernel, advanceKernel, wakeInKernel, wakeOutKernel;
    int scheme = 0, wakeGroup = -1, conservativeGroups = 0, numAtoms = 0;
    bool mixedDouble = false, wakeStale = false;
};

} // namespace

KernelImpl* createCommonFibreStokesKernel(std::string name, const Platform& platform, ComputeContext& cc) {
    return new CommonIntegrateFibreStokesStepKernel(name, platform, cc);
}
