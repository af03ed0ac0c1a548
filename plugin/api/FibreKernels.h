#ifndef FIBRE_KERNELS_H_
#define FIBRE_KERNELS_H_

#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "FibreStokesIntegrator.h"
#include "FibreChainIntegrator.h"
#include "openmm/internal/ContextImpl.h"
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

// The step of FibreStokesIntegrator (Reference and CPU; OpenCL and CUDA through the common layer).
class IntegrateFibreStokesStepKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() { return "IntegrateFibreStokesStep"; }
    IntegrateFibreStokesStepKernel(std::string name, const OpenMM::Platform& platform) : OpenMM::KernelImpl(name, platform) {}
    virtual void initialize(const OpenMM::System& system, const FibreStokesIntegrator& integrator, OpenMM::ContextImpl& context) = 0;
    // One step: forces, velocities, positions, strain, shear and the Lees-Edwards box.
    virtual void execute(OpenMM::ContextImpl& context, FibreStokesIntegrator& integrator) = 0;
    virtual double computeKineticEnergy(OpenMM::ContextImpl& context, const FibreStokesIntegrator& integrator) = 0;
    virtual int getNumFusedForces() const = 0;
    virtual int getNumThreadsUsed() const = 0;
    // Kernels that keep the wake's sources on the device copy them into the integrator's
    // wakeStrengths (toHost, for a checkpoint) or take them from there at the next step.
    virtual void syncWakeStrengths(OpenMM::ContextImpl& context, FibreStokesIntegrator& integrator, bool toHost) {}
    // Kernels that solve lubrication themselves (OpenCL, CUDA): the counters of
    // FibreLubricationForce::getSolverStatistic for those solves (others: 0).
    virtual double getSolverStatistic(int k) const { return 0.0; }
};

// The fibre-level step of FibreChainIntegrator (Reference and CPU).
class IntegrateFibreChainStepKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() { return "IntegrateFibreChainStep"; }
    IntegrateFibreChainStepKernel(std::string name, const OpenMM::Platform& platform) : OpenMM::KernelImpl(name, platform) {}
    virtual void initialize(const OpenMM::System& system, const FibreChainIntegrator& integrator,
                            OpenMM::ContextImpl& context) = 0;
    // One step: every fibre's centre and frame, its beads' positions and velocities, the bead
    // forces at the new positions, strain, shear and the re-entry into the cell.
    virtual void execute(OpenMM::ContextImpl& context, FibreChainIntegrator& integrator) = 0;
};

} // namespace FibrePlugin

#endif
