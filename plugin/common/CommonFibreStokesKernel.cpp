// Common-compute kernel (OpenCL; the same source serves CUDA) for FibreStokesIntegrator: the step
// of ReferenceFibreStokesKernel.cpp as device kernels over subunits. OpenMM computes the bonded
// forces in its own device kernels (no fusion is needed there), the wake and lubrication through
// this plugin's force kernels; the lubrication-coupled velocities come from conjugate gradients
// here (the force's own solve mode is Reference/CPU code).
//
// Positions stay as the step moved them: the kernel never asks OpenMM to reorder atoms, which
// would also translate particles by box vectors (ComputeContext::reorderAtoms). A linear flow
// K.x then sees the same unwrapped positions as on Reference and CPU, so the velocity of an
// inertial subunit stays consistent with its position in a Lees-Edwards cell, and getState's
// positions are the positions the flow was evaluated at.
#include "FibreKernels.h"
#include "CommonFibreUtilities.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/SplineFitter.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeKernel.h"
#include "openmm/common/ComputeProgram.h"
#include "openmm/common/ComputeVectorTypes.h"
#include "openmm/common/ContextSelector.h"
#include <algorithm>
#include <cmath>
#include <map>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {

// Arrays indexed by the original particle order (mobility, the wake's sources) are read through
// atomIndex, so they stay valid should OpenMM ever reorder; the rest are per step.
const char* stokesSource = R"(
inline DEVICE mixed4 fibrePosition(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection, int i) {
    real4 p = posq[i];
#ifdef USE_MIXED_PRECISION
    real4 c = posqCorrection[i];
    return make_mixed4(p.x + (mixed) c.x, p.y + (mixed) c.y, p.z + (mixed) c.z, p.w);
#else
    return make_mixed4(p.x, p.y, p.z, p.w);
#endif
}

inline DEVICE void fibreStorePosition(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, int i, mixed4 p) {
#ifdef USE_MIXED_PRECISION
    posq[i] = make_real4((real) p.x, (real) p.y, (real) p.z, (real) p.w);
    posqCorrection[i] = make_real4(p.x - (real) p.x, p.y - (real) p.y, p.z - (real) p.z, 0);
#else
    posq[i] = make_real4(p.x, p.y, p.z, p.w);
#endif
}

#if FIELD
// One component of the bicubic spline as SplineFitter::evaluate2DSpline forms it (0 outside).
inline DEVICE mixed fibreSpline(GLOBAL const mixed* RESTRICT gx, GLOBAL const mixed* RESTRICT gy,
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

// Lubrication: conjugate gradients on (W^-1 + L) w = W^-1 b + F0 as the CustomIntegrator writes
// them (integrators.py, _add_velocity_solve): w the velocity relative to a linear flow (the force
// reads velocities that way), b the free velocity relative to it, W the weight per subunit
// (its mobility, or (1 - E) times it for the exponential scheme), F(w) the force at velocities
// w and F0 = F(0) the squeeze force of the affine flow alone. The force reads the CG direction
// from the velocities (their w component, the inverse mass, is kept).
inline DEVICE mixed4 fibreAffine(mixed4 r, mixed rate) {
#if FIELD
    return make_mixed4(0, 0, 0, 0);
#else
    return make_mixed4(rate*(K0*r.x + K1*r.y + K2*r.z), rate*(K3*r.x + K4*r.y + K5*r.z), rate*(K6*r.x + K7*r.y + K8*r.z), 0);
#endif
}

inline DEVICE mixed fibreWeight(int exponential, mixed dt, mixed mob, mixed invMass) {
    return exponential ? (1 - exp(-dt*invMass/mob))*mob : mob;
}

// mode 0: b = rhs - affine, velocities 0 (for F0); 1: F0 = force, t = b/W + F0, velocities b
// (for F(b)); 2: r = p = F(b), x = b, velocities p; 3: ap = p/W - (F(p) - F0); 4: x += alpha p,
// r -= alpha ap; 5: p = r + beta p, velocities p; 6: rhs = x + affine (the solution).
KERNEL void fibreSolve(int mode, int exponential, mixed dt, mixed rate, mixed alpha, GLOBAL const real4* RESTRICT posq,
        GLOBAL const real4* RESTRICT posqCorrection, GLOBAL mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed* RESTRICT mobility, GLOBAL const mm_long* RESTRICT force, GLOBAL mixed4* RESTRICT rhs,
        GLOBAL mixed4* RESTRICT cgB, GLOBAL mixed4* RESTRICT cgF0, GLOBAL mixed4* RESTRICT cgX, GLOBAL mixed4* RESTRICT cgR,
        GLOBAL mixed4* RESTRICT cgP, GLOBAL mixed4* RESTRICT cgAp, GLOBAL mixed4* RESTRICT cgT) {
    const mixed scale = 1/(mixed) 0x100000000;
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 vm = velm[i];
        mixed W = fibreWeight(exponential, dt, mobility[atomIndex[i]], vm.w);
        mixed4 f = make_mixed4(scale*force[i], scale*force[i + PADDED_NUM_ATOMS], scale*force[i + 2*PADDED_NUM_ATOMS], 0);
        if (mode == 0) {
            mixed4 u = fibreAffine(fibrePosition(posq, posqCorrection, i), rate);
            mixed4 b = rhs[i];
            cgB[i] = make_mixed4(b.x - u.x, b.y - u.y, b.z - u.z, 0);
            velm[i] = make_mixed4(0, 0, 0, vm.w);
        }
        else if (mode == 1) {
            mixed4 b = cgB[i];
            cgF0[i] = f;
            cgT[i] = make_mixed4(b.x/W + f.x, b.y/W + f.y, b.z/W + f.z, 0);
            velm[i] = make_mixed4(b.x, b.y, b.z, vm.w);
        }
        else if (mode == 2) {
            cgR[i] = f;
            cgP[i] = f;
            cgX[i] = cgB[i];
            velm[i] = make_mixed4(f.x, f.y, f.z, vm.w);
        }
        else if (mode == 3) {
            mixed4 p = cgP[i], f0 = cgF0[i];
            cgAp[i] = make_mixed4(p.x/W - (f.x - f0.x), p.y/W - (f.y - f0.y), p.z/W - (f.z - f0.z), 0);
        }
        else if (mode == 4) {
            mixed4 p = cgP[i], ap = cgAp[i], x = cgX[i], r = cgR[i];
            cgX[i] = make_mixed4(x.x + alpha*p.x, x.y + alpha*p.y, x.z + alpha*p.z, 0);
            cgR[i] = make_mixed4(r.x - alpha*ap.x, r.y - alpha*ap.y, r.z - alpha*ap.z, 0);
        }
        else if (mode == 5) {
            mixed4 p = cgP[i], r = cgR[i];
            p = make_mixed4(r.x + alpha*p.x, r.y + alpha*p.y, r.z + alpha*p.z, 0);
            cgP[i] = p;
            velm[i] = make_mixed4(p.x, p.y, p.z, vm.w);
        }
        else {
            mixed4 u = fibreAffine(fibrePosition(posq, posqCorrection, i), rate);
            mixed4 x = cgX[i];
            rhs[i] = make_mixed4(x.x + u.x, x.y + u.y, x.z + u.z, 0);
        }
    }
}

// out[slot] = sum over subunits of a . b, by one work group.
KERNEL void fibreDot(GLOBAL const mixed4* RESTRICT a, GLOBAL const mixed4* RESTRICT b, GLOBAL mixed* RESTRICT out, int slot) {
    LOCAL mixed partial[DOT_SIZE];
    mixed sum = 0;
    for (int i = LOCAL_ID; i < NUM_ATOMS; i += LOCAL_SIZE) {
        mixed4 x = a[i], y = b[i];
        sum += x.x*y.x + x.y*y.y + x.z*y.z;
    }
    partial[LOCAL_ID] = sum;
    SYNC_THREADS;
    for (int s = DOT_SIZE/2; s > 0; s /= 2) {
        if (LOCAL_ID < s)
            partial[LOCAL_ID] += partial[LOCAL_ID + s];
        SYNC_THREADS;
    }
    if (LOCAL_ID == 0)
        out[slot] = partial[0];
}

// The exponential scheme's drag relaxation without moving: rhs = w + (v - w) E (the free
// velocity the lubrication solve starts from).
KERNEL void fibreRelax(mixed dt, GLOBAL const mixed4* RESTRICT velm, GLOBAL const int* RESTRICT atomIndex,
        GLOBAL const mixed* RESTRICT mobility, GLOBAL mixed4* RESTRICT rhs) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 vm = velm[i], f = rhs[i];
        mixed E = exp(-dt*vm.w/mobility[atomIndex[i]]);
        rhs[i] = make_mixed4(f.x + (vm.x - f.x)*E, f.y + (vm.y - f.y)*E, f.z + (vm.z - f.z)*E, 0);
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
    return sourceLiteral(value, "mixed");
}

class CommonIntegrateFibreStokesStepKernel : public IntegrateFibreStokesStepKernel {
public:
    CommonIntegrateFibreStokesStepKernel(std::string name, const Platform& platform, ComputeContext& cc)
        : IntegrateFibreStokesStepKernel(name, platform), cc(cc) {}

    void initialize(const System& system, const FibreStokesIntegrator& integrator, ContextImpl& context) override {
        cc.initializeContexts();   // as OpenMM's own integrators: the device arrays exist from here
        ContextSelector selector(cc);
        int n = system.getNumParticles();
        scheme = integrator.getScheme();
        wakeGroup = integrator.getWakeGroup();
        lubricationGroup = integrator.getLubricationGroup();
        field = integrator.usesField();
        if (lubricationGroup >= 0) {
            const FibreLubricationForce* lub = nullptr;
            for (int k = 0; k < system.getNumForces() && lub == nullptr; k++)
                if (system.getForce(k).getForceGroup() == lubricationGroup)
                    lub = dynamic_cast<const FibreLubricationForce*>(&system.getForce(k));
            if (lub == nullptr)
                throw OpenMMException("FibreStokesIntegrator: no FibreLubricationForce in the lubrication force group");
            tolerance = lub->getSolverTolerance();
            maxIterations = lub->getSolverMaxIterations();
        }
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
        if (lubricationGroup >= 0) {
            for (ComputeArray* a : {&cgB, &cgF0, &cgX, &cgR, &cgP, &cgAp, &cgT})
                a->initialize(cc, padded, 4 * elem, "fibreSolveWork");
            dots.initialize(cc, 4, elem, "fibreSolveDots");
        }
        cc.clearBuffer(wakeVel);
        cc.clearBuffer(wakeQ);
        std::map<std::string, std::string> defines;
        defines["NUM_ATOMS"] = cc.intToString(n);
        defines["PADDED_NUM_ATOMS"] = cc.intToString(padded);
        const std::vector<double>& K = integrator.getFlowGradient();
        for (int k = 0; k < 9; k++)
            defines["K" + cc.intToString(k)] = literal(K[k]);
        defines["FIELD"] = field ? "1" : "0";
        defines["DOT_SIZE"] = cc.intToString(DOT_SIZE);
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
        if (lubricationGroup >= 0) {
            solveKernel = program->createKernel("fibreSolve");
            for (int k = 0; k < 5; k++)
                solveKernel->addArg();   // mode, exponential, dt, rate, alpha
            solveKernel->addArg(cc.getPosq());
            solveKernel->addArg(correction);
            solveKernel->addArg(cc.getVelm());
            solveKernel->addArg(cc.getAtomIndexArray());
            solveKernel->addArg(mobility);
            solveKernel->addArg(cc.getLongForceBuffer());
            solveKernel->addArg(rhs);
            for (ComputeArray* a : {&cgB, &cgF0, &cgX, &cgR, &cgP, &cgAp, &cgT})
                solveKernel->addArg(*a);
            dotKernel = program->createKernel("fibreDot");
            for (int k = 0; k < 4; k++)
                dotKernel->addArg();
            relaxKernel = program->createKernel("fibreRelax");
            relaxKernel->addArg();
            relaxKernel->addArg(cc.getVelm());
            relaxKernel->addArg(cc.getAtomIndexArray());
            relaxKernel->addArg(mobility);
            relaxKernel->addArg(rhs);
        }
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
            if (g != wakeGroup && g != lubricationGroup)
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
        if (lubricationGroup >= 0) {
            if (!field)
                context.setParameter(FibreLubricationForce::FlowRate(), rate);
            context.setParameter(FibreLubricationForce::Elapsed(), 0.0);
            setReal(solveKernel, 2, dt);
            setReal(solveKernel, 3, rate);
            solveKernel->setArg(1, scheme == FibreStokesIntegrator::Exponential ? 1 : 0);
        }
        if (scheme == FibreStokesIntegrator::Heun) {
            velocity(context);
            advance(1);
            if (lubricationGroup >= 0)
                context.setParameter(FibreLubricationForce::Elapsed(), dt);
            velocity(context);
            advance(2);
            if (lubricationGroup >= 0)
                context.setParameter(FibreLubricationForce::Elapsed(), 0.0);
        }
        else if (scheme == FibreStokesIntegrator::Exponential && lubricationGroup >= 0) {
            // the relaxed free velocity, then the solve with weights (1 - E) mobility
            context.calcForcesAndEnergy(true, false, conservativeGroups);
            flowKernel->execute(numAtoms);
            setReal(relaxKernel, 0, dt);
            relaxKernel->execute(numAtoms);
            solve(context);
            advance(0);
        }
        else {
            velocity(context);
            advance(scheme == FibreStokesIntegrator::Euler ? 0 : 3);
        }
        integrator.completeStep(context, dt);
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
    double getSolverStatistic(int k) const override { return k >= 0 && k < 5 ? statistics[k] : 0.0; }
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
        if (lubricationGroup >= 0)
            solve(context);
    }

    void solveStage(int mode, double alpha = 0) {
        solveKernel->setArg(0, mode);
        setReal(solveKernel, 4, alpha);
        solveKernel->execute(numAtoms);
    }

    void lubricationForce(ContextImpl& context) {
        context.calcForcesAndEnergy(true, false, 1 << lubricationGroup);
    }

    // dots[slot] = a . b over the subunits
    void dot(ComputeArray& a, ComputeArray& b, int slot) {
        dotKernel->setArg(0, a);
        dotKernel->setArg(1, b);
        dotKernel->setArg(2, dots);
        dotKernel->setArg(3, slot);
        dotKernel->execute(DOT_SIZE, DOT_SIZE);
    }

    std::vector<double> downloadDots() {
        std::vector<double> out(4);
        if (mixedDouble)
            dots.download(out);
        else {
            std::vector<float> f(4);
            dots.download(f);
            out.assign(f.begin(), f.end());
        }
        return out;
    }

    // rhs := the lubrication-coupled velocity for the free velocity rhs (conjugate gradients; one
    // lubrication force evaluation per iteration, two to start).
    void solve(ContextImpl& context) {
        solveStage(0);
        lubricationForce(context);
        solveStage(1);
        lubricationForce(context);
        solveStage(2);
        dot(cgR, cgR, 0);
        dot(cgT, cgT, 1);
        std::vector<double> d = downloadDots();
        double rr = d[0], goal = tolerance * tolerance * d[1];
        int iterations = 0;
        while (rr > goal + 1e-300 && iterations < maxIterations) {
            lubricationForce(context);
            solveStage(3);
            dot(cgP, cgAp, 2);
            double pap = downloadDots()[2];
            solveStage(4, rr / pap);
            dot(cgR, cgR, 0);
            double next = downloadDots()[0];
            solveStage(5, next / rr);
            rr = next;
            iterations++;
        }
        solveStage(6);
        statistics[0] += 1;
        statistics[1] += iterations;
        statistics[2] = std::max(statistics[2], (double) iterations);
        if (rr > goal + 1e-300)
            statistics[3] += 1;
        statistics[4] = std::max(statistics[4], d[1] > 0 ? std::sqrt(rr / d[1]) : 0.0);
    }

    void advance(int mode) {
        advanceKernel->setArg(0, mode);
        advanceKernel->execute(numAtoms);
    }

    static const int DOT_SIZE = 128;
    ComputeContext& cc;
    ComputeArray mobility, flowAt, rhs, start, k1, wakeVel, saved, wakeQ, gridX, gridY, coeffX, coeffY;
    ComputeArray cgB, cgF0, cgX, cgR, cgP, cgAp, cgT, dots;
    ComputeKernel flowKernel, advanceKernel, wakeInKernel, wakeOutKernel, solveKernel, dotKernel, relaxKernel;
    int scheme = 0, wakeGroup = -1, lubricationGroup = -1, conservativeGroups = 0, numAtoms = 0, maxIterations = 0;
    double tolerance = 0, statistics[5] = {0, 0, 0, 0, 0};
    bool mixedDouble = false, wakeStale = false, field = false;
};

} // namespace

KernelImpl* createCommonFibreStokesKernel(std::string name, const Platform& platform, ComputeContext& cc) {
    return new CommonIntegrateFibreStokesStepKernel(name, platform, cc);
}
