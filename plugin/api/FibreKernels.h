#ifndef FIBRE_KERNELS_H_
#define FIBRE_KERNELS_H_

#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "openmm/KernelImpl.h"
#include "openmm/System.h"
#include "openmm/Platform.h"
#include <string>

namespace FibrePlugin {

// The kernel each platform implements for FibreLubricationForce.
class CalcFibreLubricationForceKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() { return "CalcFibreLubricationForce"; }
    CalcFibreLubricationForceKernel(std::string name, const OpenMM::Platform& platform) : OpenMM::KernelImpl(name, platform) {}
    virtual void initialize(const OpenMM::System& system, const FibreLubricationForce& force) = 0;
    // Adds the lubrication forces for the current positions and velocities; returns 0 (no energy).
    virtual double execute(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy) = 0;
    // FibreLubricationForce::getSolverStatistic (kernels without solve mode: 0).
    virtual double getSolverStatistic(int k) const { return 0.0; }
};

// The kernel each platform implements for FibreWakeForce.
class CalcFibreWakeForceKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() { return "CalcFibreWakeForce"; }
    CalcFibreWakeForceKernel(std::string name, const OpenMM::Platform& platform) : OpenMM::KernelImpl(name, platform) {}
    virtual void initialize(const OpenMM::System& system, const FibreWakeForce& force) = 0;
    virtual double execute(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy) = 0;
};

} // namespace FibrePlugin

#endif
