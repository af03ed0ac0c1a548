#include "FibreLubricationForce.h"
#include "FibreLubricationForceImpl.h"
#include "FibreKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/AssertionUtilities.h"
#include <algorithm>
#include <cmath>

using namespace FibrePlugin;
using namespace OpenMM;

FibreLubricationForce::FibreLubricationForce(double viscosity, double cutoffGap, double contactGap)
    : viscosity(viscosity), cutoffGap(cutoffGap), contactGap(contactGap), tolerance(1e-10), usePeriodic(false),
      shifted(false), solve(false), maxIterations(1000), gradient(9, 0.0) {
    if (!(viscosity > 0) || !std::isfinite(viscosity))
        throw OpenMMException("FibreLubricationForce: viscosity must be > 0");
    if (!(contactGap > 0) || !std::isfinite(contactGap))
        throw OpenMMException("FibreLubricationForce: contact gap must be > 0");
    if (!(cutoffGap > contactGap) || !std::isfinite(cutoffGap))
        throw OpenMMException("FibreLubricationForce: cutoff gap must be finite and larger than the contact gap");
}

int FibreLubricationForce::addParticle(int body, double radius) {
    if (!(radius > 0))
        throw OpenMMException("FibreLubricationForce: subunit radius must be > 0");
    bodies.push_back(body);
    radii.push_back(radius);
    return (int) bodies.size() - 1;
}

void FibreLubricationForce::getParticleParameters(int index, int& body, double& radius) const {
    ASSERT_VALID_INDEX(index, bodies);
    body = bodies[index];
    radius = radii[index];
}

void FibreLubricationForce::setParticleParameters(int index, int body, double radius) {
    ASSERT_VALID_INDEX(index, bodies);
    if (!(radius > 0))
        throw OpenMMException("FibreLubricationForce: subunit radius must be > 0");
    bodies[index] = body;
    radii[index] = radius;
}

void FibreLubricationForce::setFlowGradient(const std::vector<double>& values) {
    if (values.size() != 9)
        throw OpenMMException("FibreLubricationForce: the flow gradient needs 9 values (row-major 3x3)");
    for (double g : values)
        if (!std::isfinite(g))
            throw OpenMMException("FibreLubricationForce: the flow gradient must be finite");
    gradient = values;
}

void FibreLubricationForce::setSolverTolerance(double value) {
    if (!(value > 0 && value < 1))
        throw OpenMMException("FibreLubricationForce: the solver tolerance must be in (0, 1)");
    tolerance = value;
}

void FibreLubricationForce::setSolverMaxIterations(int value) {
    if (value < 1)
        throw OpenMMException("FibreLubricationForce: the solver needs at least one iteration");
    maxIterations = value;
}

double FibreLubricationForce::getSolverStatistic(Context& context, int k) {
    if (k < 0 || k > 4)
        throw OpenMMException("FibreLubricationForce: solver statistic index must be 0..4");
    return dynamic_cast<FibreLubricationForceImpl&>(getImplInContext(context)).getSolverStatistic(k);
}

bool FibreLubricationForce::usesFlowGradient() const {
    for (double g : gradient)
        if (g != 0.0)
            return true;
    return false;
}

double FibreLubricationForce::getMaxInteractionDistance() const {
    double amax = 0;
    for (double a : radii)
        amax = std::max(amax, a);
    return 2 * amax + cutoffGap;
}

ForceImpl* FibreLubricationForce::createImpl() const {
    return new FibreLubricationForceImpl(*this);
}

void FibreLubricationForceImpl::initialize(ContextImpl& context) {
    if (owner.getNumParticles() != context.getSystem().getNumParticles())
        throw OpenMMException("FibreLubricationForce must have exactly as many particles as the System");
    kernel = context.getPlatform().createKernel(CalcFibreLubricationForceKernel::Name(), context);
    kernel.getAs<CalcFibreLubricationForceKernel>().initialize(context.getSystem(), owner);
}

double FibreLubricationForceImpl::calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) {
    if ((groups & (1 << owner.getForceGroup())) != 0)
        return kernel.getAs<CalcFibreLubricationForceKernel>().execute(context, includeForces, includeEnergy);
    return 0.0;
}

std::vector<std::string> FibreLubricationForceImpl::getKernelNames() {
    return {CalcFibreLubricationForceKernel::Name()};
}

double FibreLubricationForceImpl::getSolverStatistic(int k) {
    return kernel.getAs<CalcFibreLubricationForceKernel>().getSolverStatistic(k);
}
