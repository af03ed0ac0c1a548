#ifndef FIBRE_LUBRICATION_FORCE_IMPL_H_
#define FIBRE_LUBRICATION_FORCE_IMPL_H_

#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "openmm/internal/ForceImpl.h"
#include "openmm/Kernel.h"
#include <map>
#include <string>
#include <vector>

namespace FibrePlugin {

class FibreLubricationForceImpl : public OpenMM::ForceImpl {
public:
    explicit FibreLubricationForceImpl(const FibreLubricationForce& owner) : owner(owner) {}
    void initialize(OpenMM::ContextImpl& context) override;
    const FibreLubricationForce& getOwner() const override { return owner; }
    void updateContextState(OpenMM::ContextImpl& context, bool& forcesInvalid) override {}
    double calcForcesAndEnergy(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy, int groups) override;
    std::map<std::string, double> getDefaultParameters() override {
        return {{FibreLubricationForce::FlowRate(), 1.0}, {FibreLubricationForce::SolvePass(), 0.0},
                {FibreLubricationForce::Weight(), 1.0}, {FibreLubricationForce::CrossingHorizon(), 0.0},
                {FibreLubricationForce::Elapsed(), 0.0}};
    }
    std::vector<std::string> getKernelNames() override;
    double getSolverStatistic(int k);
private:
    const FibreLubricationForce& owner;
    OpenMM::Kernel kernel;
};

class FibreWakeForceImpl : public OpenMM::ForceImpl {
public:
    explicit FibreWakeForceImpl(const FibreWakeForce& owner) : owner(owner) {}
    void initialize(OpenMM::ContextImpl& context) override;
    const FibreWakeForce& getOwner() const override { return owner; }
    void updateContextState(OpenMM::ContextImpl& context, bool& forcesInvalid) override {}
    double calcForcesAndEnergy(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy, int groups) override;
    std::map<std::string, double> getDefaultParameters() override {
        return {{FibreWakeForce::SolvePass(), 0.0}};
    }
    std::vector<std::string> getKernelNames() override;
private:
    const FibreWakeForce& owner;
    OpenMM::Kernel kernel;
};

} // namespace FibrePlugin

#endif
