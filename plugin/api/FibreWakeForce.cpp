#include "FibreWakeForce.h"
#include "FibreLubricationForceImpl.h"
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/AssertionUtilities.h"
#include <cmath>

using namespace FibrePlugin;
using namespace OpenMM;

FibreWakeForce::FibreWakeForce(double viscosity) : viscosity(viscosity), window(0), layers(1), excludeSameBody(false), usePeriodic(false) {
    if (!(viscosity > 0) || !std::isfinite(viscosity))
        throw OpenMMException("FibreWakeForce: viscosity must be > 0");
}

int FibreWakeForce::addParticle(int body, double radius) {
    if (!(radius > 0))
        throw OpenMMException("FibreWakeForce: subunit radius must be > 0");
    bodies.push_back(body);
    radii.push_back(radius);
    return (int) bodies.size() - 1;
}

void FibreWakeForce::getParticleParameters(int index, int& body, double& radius) const {
    ASSERT_VALID_INDEX(index, bodies);
    body = bodies[index];
    radius = radii[index];
}

void FibreWakeForce::setLayers(int value) {
    if (value < 0 || value > 10)
        throw OpenMMException("FibreWakeForce: image layers must be 0..10");
    layers = value;
}

void FibreWakeForce::setWindow(double radius) {
    if (!(radius >= 0) || !std::isfinite(radius))
        throw OpenMMException("FibreWakeForce: the window of influence must be a finite distance >= 0 (0: none)");
    window = radius;
}

ForceImpl* FibreWakeForce::createImpl() const {
    return new FibreWakeForceImpl(*this);
}

void FibreWakeForceImpl::initialize(ContextImpl& context) {
    if (owner.getNumParticles() != context.getSystem().getNumParticles())
        throw OpenMMException("FibreWakeForce must have exactly as many particles as the System");
    kernel = context.getPlatform().createKernel(CalcFibreWakeForceKernel::Name(), context);
    kernel.getAs<CalcFibreWakeForceKernel>().initialize(context.getSystem(), owner);
}

double FibreWakeForceImpl::calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) {
    if ((groups & (1 << owner.getForceGroup())) != 0)
        return kernel.getAs<CalcFibreWakeForceKernel>().execute(context, includeForces, includeEnergy);
    return 0.0;
}

std::vector<std::string> FibreWakeForceImpl::getKernelNames() {
    return {CalcFibreWakeForceKernel::Name()};
}
