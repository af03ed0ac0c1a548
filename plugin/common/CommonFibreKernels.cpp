// Common-compute kernel (OpenCL; the same source serves CUDA) for FibreLubricationForce. The pair
// force is central, F_i = -(r_j - r_i) dEdR with dEdR = c (r_j - r_i).(v_i - v_j) / r^2, so it is
// evaluated inside OpenMM's own tiled neighbour-list kernel (NonbondedUtilities), which brings
// cutoffs, periodic (also triclinic) boxes and atom reordering with it. Velocities enter as a
// per-atom parameter bound to the context's velm array.
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeForceInfo.h"
#include "openmm/common/ComputeParameterInfo.h"
#include "openmm/common/NonbondedUtilities.h"
#include "openmm/common/ContextSelector.h"
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLPlatform.h"
#include "openmm/KernelFactory.h"
#include "openmm/internal/windowsExport.h"
#include <cmath>
#include <sstream>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {

class LubricationForceInfo : public ComputeForceInfo {
public:
    explicit LubricationForceInfo(const FibreLubricationForce& force) : force(force) {}
    bool areParticlesIdentical(int p1, int p2) override {
        // Reordering may swap only subunits of the same body with the same radius, so the
        // per-atom body array (kept in the original order) stays valid.
        int b1, b2;
        double a1, a2;
        force.getParticleParameters(p1, b1, a1);
        force.getParticleParameters(p2, b2, a2);
        return b1 == b2 && a1 == a2;
    }
private:
    const FibreLubricationForce& force;
};

std::string literal(double value) {
    std::stringstream s;
    s.precision(17);
    s << "((real) " << std::scientific << value << ")";
    return s.str();
}

class CommonCalcFibreLubricationForceKernel : public CalcFibreLubricationForceKernel {
public:
    CommonCalcFibreLubricationForceKernel(std::string name, const Platform& platform, ComputeContext& cc)
        : CalcFibreLubricationForceKernel(name, platform), cc(cc) {}
    void initialize(const System& system, const FibreLubricationForce& force) override {
        ContextSelector selector(cc);
        int n = force.getNumParticles();
        std::vector<float> params(2 * cc.getPaddedNumAtoms(), 0.0f);
        for (int i = 0; i < cc.getPaddedNumAtoms(); i++) {
            // Padding atoms get unique negative bodies and unit radius; they never interact
            // (the neighbour kernel excludes them), the values only keep the arithmetic finite.
            params[2 * i] = (float) (-1 - i);
            params[2 * i + 1] = 1.0f;
        }
        for (int i = 0; i < n; i++) {
            int body;
            double radius;
            force.getParticleParameters(i, body, radius);
            params[2 * i] = (float) body;
            params[2 * i + 1] = (float) radius;
        }
        bodyRadius.initialize<float>(cc, 2 * cc.getPaddedNumAtoms(), "fibreBodyRadius");
        bodyRadius.upload(params);
        double cutoff = force.getMaxInteractionDistance();
        const std::vector<double>& g = force.getFlowGradient();
        bool useGradient = force.usesFlowGradient();
        std::string rate;
        if (useGradient) {
            int index = cc.registerGlobalParam(FibreLubricationForce::FlowRate());
            rate = "fibreGlobals[" + cc.intToString(index) + "]";
        }
        std::stringstream src;
        src << "if (atom1 != atom2 && atom1 < NUM_ATOMS && atom2 < NUM_ATOMS && r2 < " << literal(cutoff * cutoff) << ") {\n"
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
            << "}\n";
        std::vector<std::vector<int> > exclusions(n);
        for (int i = 0; i < n; i++)
            exclusions[i].push_back(i);
        NonbondedUtilities& nb = cc.getNonbondedUtilities();
        nb.addInteraction(true, force.usesPeriodicBoundaryConditions(), false, cutoff, exclusions, src.str(), force.getForceGroup());
        nb.addParameter(ComputeParameterInfo(bodyRadius, "fibreBodyRadius", "float", 2));
        bool doubleVel = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
        nb.addParameter(ComputeParameterInfo(cc.getVelm(), "fibreVel", doubleVel ? "double" : "float", 4));
        if (useGradient)
            nb.addArgument(ComputeParameterInfo(cc.getGlobalParamValues(), "fibreGlobals", "real", 1));
        cc.addForce(new LubricationForceInfo(force));
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        // The interaction itself runs later, inside the shared nonbonded kernel; it reads the
        // flow rate from the global parameter array, brought up to date here.
        ContextSelector selector(cc);
        cc.updateGlobalParamValues();
        return 0.0;
    }
private:
    ComputeContext& cc;
    ComputeArray bodyRadius;
};

class OpenCLFibreKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        OpenCLPlatform::PlatformData& data = *static_cast<OpenCLPlatform::PlatformData*>(context.getPlatformData());
        ComputeContext& cc = *data.contexts[0];
        if (name == CalcFibreLubricationForceKernel::Name())
            return new CommonCalcFibreLubricationForceKernel(name, platform, cc);
        throw OpenMMException("openmm-fibre: unknown kernel " + name);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    try {
        Platform& platform = Platform::getPlatformByName("OpenCL");
        platform.registerKernelFactory(CalcFibreLubricationForceKernel::Name(), new OpenCLFibreKernelFactory());
    }
    catch (std::exception&) {
        // No OpenCL platform here.
    }
}
