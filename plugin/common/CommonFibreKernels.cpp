// Common-compute kernels (OpenCL; the same source serves CUDA) for FibreLubricationForce. The pair
// force is central, F_i = -(r_j - r_i) dEdR with dEdR = c (r_j - r_i).(v_i - v_j) / r^2, so it is
// evaluated inside OpenMM's own tiled neighbour-list kernel (NonbondedUtilities), which brings
// cutoffs, periodic (also triclinic) boxes and atom reordering with it. Velocities enter as a
// per-atom parameter bound to the context's velm array.
#include "FibreKernels.h"
#include "CommonFibreUtilities.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeForceInfo.h"
#include "openmm/common/ComputeParameterInfo.h"
#include "openmm/common/NonbondedUtilities.h"
#include "openmm/common/ContextSelector.h"
#include "openmm/common/ComputeKernel.h"
#include "openmm/common/ComputeProgram.h"
#include "openmm/common/ComputeVectorTypes.h"
#include <map>
#ifdef FIBRE_CUDA
#include "openmm/cuda/CudaContext.h"
#include "openmm/cuda/CudaPlatform.h"
#else
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLPlatform.h"
#endif
#include "openmm/KernelFactory.h"
#include "openmm/internal/windowsExport.h"
#include <cmath>
#include <sstream>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

// CommonFibreStokesKernel.cpp
KernelImpl* createCommonFibreStokesKernel(std::string name, const Platform& platform, ComputeContext& cc);

namespace {

// Reordering may swap only subunits of the same body with the same radius, so the per-atom
// (body, radius) arrays, kept in the original order, stay valid. FORCE has getParticleParameters.
template <class FORCE>
class BodyForceInfo : public ComputeForceInfo {
public:
    explicit BodyForceInfo(const FORCE& force) : force(force) {}
    bool areParticlesIdentical(int p1, int p2) override {
        int b1, b2;
        double a1, a2;
        force.getParticleParameters(p1, b1, a1);
        force.getParticleParameters(p2, b2, a2);
        return b1 == b2 && a1 == a2;
    }
private:
    const FORCE& force;
};

// Per atom (body, radius) as float2. Padding atoms get unique negative bodies and unit radius:
// they never interact (the kernels skip atoms beyond NUM_ATOMS), the values only keep the
// arithmetic finite.
template <class FORCE>
void uploadBodyRadius(ComputeContext& cc, const FORCE& force, ComputeArray& array, const std::string& name) {
    std::vector<float> params(2 * cc.getPaddedNumAtoms(), 1.0f);
    for (int i = 0; i < cc.getPaddedNumAtoms(); i++)
        params[2 * i] = (float) (-1 - i);
    for (int i = 0; i < force.getNumParticles(); i++) {
        int body;
        double radius;
        force.getParticleParameters(i, body, radius);
        params[2 * i] = (float) body;
        params[2 * i + 1] = (float) radius;
    }
    array.initialize<float>(cc, 2 * cc.getPaddedNumAtoms(), name);
    array.upload(params);
}

std::string literal(double value) {
    return sourceLiteral(value, "real");
}

class CommonCalcFibreLubricationForceKernel : public CalcFibreLubricationForceKernel {
public:
    CommonCalcFibreLubricationForceKernel(std::string name, const Platform& platform, ComputeContext& cc)
        : CalcFibreLubricationForceKernel(name, platform), cc(cc) {}
    void initialize(const System& system, const FibreLubricationForce& force) override {
        if (force.getSolve())
            throw OpenMMException("FibreLubricationForce: solve mode runs on the Reference and CPU platforms only; "
                                  "on OpenCL/CUDA the integrator solves with the force's matrix-vector product");
        ContextSelector selector(cc);
        uploadBodyRadius(cc, force, bodyRadius, "fibreBodyRadius");
        double cutoff = force.getMaxInteractionDistance();
        const std::vector<double>& g = force.getFlowGradient();
        bool useGradient = force.usesFlowGradient();
        std::string rate, elapsed;
        bool periodic = force.usesPeriodicBoundaryConditions();
        // Lees-Edwards images moved by the flow since the box was set (FibreLubricationForce::
        // Elapsed()): for simple shear only the images across y move, by n_y tau rate G (0, L_y, 0).
        // The neighbour list is built with a margin for that move, and the cutoff applied after it.
        bool moving = periodic && useGradient;
        double margin = 0.0, ly = 0.0;
        if (useGradient) {
            int index = cc.registerGlobalParam(FibreLubricationForce::FlowRate());
            rate = "fibreGlobals[" + cc.intToString(index) + "]";
        }
        if (moving) {
            int index = cc.registerGlobalParam(FibreLubricationForce::Elapsed());
            elapsed = "fibreGlobals[" + cc.intToString(index) + "]";
            Vec3 a, b, c;
            system.getDefaultPeriodicBoxVectors(a, b, c);
            ly = b[1];
            margin = FibreLubricationForce::MovingImageMargin() * ly;
        }
        std::stringstream src;
        src << "if (atom1 != atom2 && atom1 < NUM_ATOMS && atom2 < NUM_ATOMS) {\n";
        if (moving) {
            // the image's lattice row n_y from the pair's periodic shift, then the flow's move of it
            src << "    real fibreShift = " << elapsed << "*" << rate << ";\n"
                << "    if (fibreShift != 0) {\n"
                << "        real fibreRow = round((delta.y - (fibrePos2.y - fibrePos1.y))/" << literal(ly) << ");\n";
            const char* comp[3] = {"x", "y", "z"};
            for (int i = 0; i < 3; i++)
                src << "        delta." << comp[i] << " += fibreRow*fibreShift*" << literal(g[3 * i + 1] * ly) << ";\n";
            src << "        r2 = delta.x*delta.x + delta.y*delta.y + delta.z*delta.z;\n"
                << "        invR = RSQRT(r2);\n"
                << "        r = r2*invR;\n"
                << "    }\n";
        }
        src << "  if (r2 < " << literal(cutoff * cutoff) << ") {\n"
            << "    float2 br1 = fibreBodyRadius1, br2 = fibreBodyRadius2;\n"
            << "    real gap = r - (real) br1.y - (real) br2.y;\n"
            << "    if (br1.x != br2.x && gap <= " << literal(force.getCutoffGap()) << ") {\n"
            << "        real a = 2*(real) br1.y*(real) br2.y/((real) br1.y + (real) br2.y);\n"
            << "        real c = " << literal(3 * M_PI * force.getViscosity()) << "*a*a*(1/max(gap, " << literal(force.getContactGap())
            << ") - " << literal(force.getShifted() ? 1 / force.getCutoffGap() : 0.0) << ");\n"
            << "        real dvx = (real) (fibreVel1.x - fibreVel2.x), dvy = (real) (fibreVel1.y - fibreVel2.y), dvz = (real) (fibreVel1.z - fibreVel2.z);\n";
        if (useGradient) {
            // Velocities relative to the flow: subtract the flow velocity difference to the image.
            const char* comp[3] = {"dvx", "dvy", "dvz"};
            for (int i = 0; i < 3; i++)
                src << "        " << comp[i] << " -= (real) " << rate << "*(" << literal(g[3 * i]) << "*delta.x + "
                    << literal(g[3 * i + 1]) << "*delta.y + " << literal(g[3 * i + 2]) << "*delta.z);\n";
        }
        src
            << "        dEdR += c*(delta.x*dvx + delta.y*dvy + delta.z*dvz)*invR*invR;\n"
            << "    }\n"
            << "  }\n"
            << "}\n";
        int n = force.getNumParticles();
        std::vector<std::vector<int> > exclusions(n);
        for (int i = 0; i < n; i++)
            exclusions[i].push_back(i);
        NonbondedUtilities& nb = cc.getNonbondedUtilities();
        nb.addInteraction(true, periodic, false, cutoff + margin, exclusions, src.str(), force.getForceGroup());
        nb.addParameter(ComputeParameterInfo(bodyRadius, "fibreBodyRadius", "float", 2));
        bool doubleVel = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
        nb.addParameter(ComputeParameterInfo(cc.getVelm(), "fibreVel", doubleVel ? "double" : "float", 4));
        if (moving)
            nb.addParameter(ComputeParameterInfo(cc.getPosq(), "fibrePos", "real", 4));
        if (useGradient)
            nb.addArgument(ComputeParameterInfo(cc.getGlobalParamValues(), "fibreGlobals", "real", 1));
        cc.addForce(new BodyForceInfo<FibreLubricationForce>(force));
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        // The interaction itself runs later, inside the shared nonbonded kernel; it reads the
        // flow rate from the global parameter array, brought up to date here.
        if (context.getParameter(FibreLubricationForce::CrossingHorizon()) != 0)
            throw OpenMMException("FibreLubricationForce: crossing mode runs on the Reference and CPU platforms only");
        ContextSelector selector(cc);
        cc.updateGlobalParamValues();
        return 0.0;
    }
private:
    ComputeContext& cc;
    ComputeArray bodyRadius;
};

// Per subunit: (body, radius) as float2; the drag 6 pi eta a is formed in the kernel's precision.
// One work item per subunit i sums over all j and the image lattice; each writes only its own
// force, so no atomics are needed.
const char* wakeSource = R"(
KERNEL void computeWake(GLOBAL const real4* RESTRICT posq, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL mm_long* RESTRICT forceBuffers, GLOBAL const float2* RESTRICT bodyRadius,
        real4 boxA, real4 boxB, real4 boxC) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        real4 pi = posq[i];
        float2 bi = bodyRadius[i];
        real vx = 0, vy = 0, vz = 0;
        for (int j = 0; j < NUM_ATOMS; j++) {
            real4 pj = posq[j];
            mixed4 qj = velm[j];
            real qx = (real) qj.x, qy = (real) qj.y, qz = (real) qj.z;
            real dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
#if PERIODIC
            real s = round(dz/boxC.z);
            dx -= s*boxC.x; dy -= s*boxC.y; dz -= s*boxC.z;
            s = round(dy/boxB.y);
            dx -= s*boxB.x; dy -= s*boxB.y;
            s = round(dx/boxA.x);
            dx -= s*boxA.x;
#endif
            bool sameBody = (bodyRadius[j].x == bi.x);
            for (int a = -LAYERS; a <= LAYERS; a++)
                for (int b = -LAYERS; b <= LAYERS; b++)
                    for (int c = -LAYERS; c <= LAYERS; c++) {
                        bool primary = (a == 0 && b == 0 && c == 0);
                        if (primary && (i == j || (EXCLUDE && sameBody)))
                            continue;
                        real ex = dx + a*boxA.x + b*boxB.x + c*boxC.x;
                        real ey = dy + b*boxB.y + c*boxC.y;
                        real ez = dz + c*boxC.z;
                        real r2 = ex*ex + ey*ey + ez*ez;
                        if (r2 == 0)
                            continue;
#if WINDOW
                        if (r2 > WINDOW2)
                            continue;
#endif
                        real invR = RSQRT(r2);
                        real dq = (ex*qx + ey*qy + ez*qz)*invR*invR;
                        real w = OSEEN*invR;
                        vx += w*(qx + ex*dq);
                        vy += w*(qy + ey*dq);
                        vz += w*(qz + ez*dq);
                    }
        }
        real zeta = DRAG*(real) bi.y;
        forceBuffers[i] += (mm_long) (zeta*vx*0x100000000);
        forceBuffers[i+PADDED_NUM_ATOMS] += (mm_long) (zeta*vy*0x100000000);
        forceBuffers[i+2*PADDED_NUM_ATOMS] += (mm_long) (zeta*vz*0x100000000);
    }
}
)";

class CommonCalcFibreWakeForceKernel : public CalcFibreWakeForceKernel {
public:
    CommonCalcFibreWakeForceKernel(std::string name, const Platform& platform, ComputeContext& cc)
        : CalcFibreWakeForceKernel(name, platform), cc(cc) {}
    void initialize(const System& system, const FibreWakeForce& force) override {
        ContextSelector selector(cc);
        uploadBodyRadius(cc, force, bodyRadius, "fibreWakeBodyRadius");
        periodic = force.usesPeriodicBoundaryConditions();
        std::map<std::string, std::string> defines;
        defines["NUM_ATOMS"] = cc.intToString(cc.getNumAtoms());
        defines["PADDED_NUM_ATOMS"] = cc.intToString(cc.getPaddedNumAtoms());
        defines["PERIODIC"] = periodic ? "1" : "0";
        defines["LAYERS"] = cc.intToString(periodic ? force.getLayers() : 0);
        defines["EXCLUDE"] = force.getExcludeSameBody() ? "1" : "0";
        defines["WINDOW"] = force.getWindow() > 0 ? "1" : "0";
        defines["WINDOW2"] = literal(force.getWindow() * force.getWindow());
        defines["OSEEN"] = literal(1.0 / (8 * M_PI * force.getViscosity()));
        defines["DRAG"] = literal(6 * M_PI * force.getViscosity());
        ComputeProgram program = cc.compileProgram(wakeSource, defines);
        kernel = program->createKernel("computeWake");
        kernel->addArg(cc.getPosq());
        kernel->addArg(cc.getVelm());
        kernel->addArg(cc.getLongForceBuffer());
        kernel->addArg(bodyRadius);
        for (int k = 0; k < 3; k++)
            kernel->addArg();
        cc.addForce(new BodyForceInfo<FibreWakeForce>(force));
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        if (!includeForces)
            return 0.0;
        ContextSelector selector(cc);
        Vec3 box[3];
        cc.getPeriodicBoxVectors(box[0], box[1], box[2]);
        for (int k = 0; k < 3; k++) {
            if (cc.getUseDoublePrecision())
                kernel->setArg(4 + k, mm_double4(box[k][0], box[k][1], box[k][2], 0));
            else
                kernel->setArg(4 + k, mm_float4((float) box[k][0], (float) box[k][1], (float) box[k][2], 0));
        }
        kernel->execute(cc.getNumAtoms());
        return 0.0;
    }
private:
    ComputeContext& cc;
    ComputeArray bodyRadius;
    ComputeKernel kernel;
    bool periodic;
};

// One factory per build of this file: OpenCL, or CUDA with FIBRE_CUDA defined (same kernels).
#ifdef FIBRE_CUDA
typedef CudaPlatform FibreComputePlatform;
const char* FIBRE_PLATFORM = "CUDA";
#else
typedef OpenCLPlatform FibreComputePlatform;
const char* FIBRE_PLATFORM = "OpenCL";
#endif

class FibreComputeKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        FibreComputePlatform::PlatformData& data = *static_cast<FibreComputePlatform::PlatformData*>(context.getPlatformData());
        ComputeContext& cc = *data.contexts[0];
        if (name == CalcFibreLubricationForceKernel::Name())
            return new CommonCalcFibreLubricationForceKernel(name, platform, cc);
        if (name == CalcFibreWakeForceKernel::Name())
            return new CommonCalcFibreWakeForceKernel(name, platform, cc);
        if (name == IntegrateFibreStokesStepKernel::Name())
            return createCommonFibreStokesKernel(name, platform, cc);
        throw OpenMMException("openmm-fibre: unknown kernel " + name);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    try {
        Platform& platform = Platform::getPlatformByName(FIBRE_PLATFORM);
        for (const std::string& name : {CalcFibreLubricationForceKernel::Name(), CalcFibreWakeForceKernel::Name(),
                                        IntegrateFibreStokesStepKernel::Name()})
            platform.registerKernelFactory(name, new FibreComputeKernelFactory());
    }
    catch (std::exception&) {
        // No such platform here.
    }
}
