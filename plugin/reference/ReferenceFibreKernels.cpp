// Reference (and CPU) platform kernel for FibreLubricationForce: OpenMM's voxel-hash neighbour
// list over centre distances up to 2 max(a) + cutoff gap, then the squeeze force on each pair.
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/reference/ReferenceForce.h"
#include "openmm/reference/ReferenceNeighborList.h"
#include "openmm/KernelFactory.h"
#include "openmm/internal/windowsExport.h"
#include <algorithm>
#include <cmath>
#include <set>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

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
        noExclusions.resize(n);
        if (periodic) {
            Vec3 a, b, c;
            system.getDefaultPeriodicBoxVectors(a, b, c);
            double minEdge = std::min(a[0], std::min(b[1], c[2]));
            if (maxDistance > 0.5 * minEdge)
                throw OpenMMException("FibreLubricationForce: the interaction distance exceeds half the periodic box");
        }
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) override {
        if (!includeForces)
            return 0.0;
        ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& x = *data->positions;
        const std::vector<Vec3>& v = *data->velocities;
        std::vector<Vec3>& f = *data->forces;
        const Vec3* box = data->periodicBoxVectors;
        double rate = useGradient ? context.getParameter(FibreLubricationForce::FlowRate()) : 0.0;
        // Between position updates (the integrators' velocity solves evaluate this force many
        // times at fixed positions) the pair list is reused.
        bool moved = (x.size() != cachedPositions.size());
        for (size_t i = 0; !moved && i < x.size(); i++)
            moved = (x[i] != cachedPositions[i]);
        for (int k = 0; !moved && periodic && k < 3; k++)
            moved = (box[k] != cachedBox[k]);
        if (moved) {
            computeNeighborListVoxelHash(pairs, (int) x.size(), x, noExclusions, box, periodic, maxDistance, 0.0, false);
            cachedPositions = x;
            if (periodic)
                for (int k = 0; k < 3; k++)
                    cachedBox[k] = box[k];
        }
        double delta[ReferenceForce::LastDeltaRIndex];
        for (const AtomPair& p : pairs) {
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
            double c = prefactor * a * a * (1 / std::max(gap, contactGap) - shift);
            Vec3 d(delta[ReferenceForce::XIndex], delta[ReferenceForce::YIndex], delta[ReferenceForce::ZIndex]); // r_j - r_i
            // F_i = -c n (n . (v_i - v_j')) with n = -d / r; v_j' the velocity of the image of j
            // at r_i + d when the velocities are relative to the flow (see the force's header).
            Vec3 dv = v[i] - v[j];
            if (useGradient)
                dv -= Vec3(gradient[0] * d[0] + gradient[1] * d[1] + gradient[2] * d[2],
                           gradient[3] * d[0] + gradient[4] * d[1] + gradient[5] * d[2],
                           gradient[6] * d[0] + gradient[7] * d[1] + gradient[8] * d[2]) * rate;
            double s = c * d.dot(dv) / (r * r);
            f[i] -= d * s;
            f[j] += d * s;
        }
        return 0.0;
    }
private:
    std::vector<int> bodies;
    std::vector<double> radii, gradient;
    bool useGradient;
    std::vector<std::set<int> > noExclusions;
    NeighborList pairs;
    std::vector<Vec3> cachedPositions;
    Vec3 cachedBox[3];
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
                            if (r2 == 0)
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
    double oseen;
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
        }
        catch (std::exception&) {
            // That platform is not present.
        }
    }
}
