// XML serialization of FibreLubricationForce (System XML, copy.deepcopy, checkpoints of Systems).
#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "openmm/serialization/SerializationProxy.h"
#include "openmm/serialization/SerializationNode.h"
#include "openmm/internal/windowsExport.h"
#include <string>
#include <vector>

using namespace FibrePlugin;
using namespace OpenMM;

namespace {

// Both forces hold (body, radius) per subunit.
template <class FORCE>
void serializeParticles(const FORCE& force, SerializationNode& node) {
    SerializationNode& particles = node.createChildNode("Particles");
    for (int i = 0; i < force.getNumParticles(); i++) {
        int body;
        double radius;
        force.getParticleParameters(i, body, radius);
        particles.createChildNode("Particle").setIntProperty("body", body).setDoubleProperty("radius", radius);
    }
}

template <class FORCE>
void deserializeParticles(const SerializationNode& node, FORCE& force) {
    for (const SerializationNode& p : node.getChildNode("Particles").getChildren())
        force.addParticle(p.getIntProperty("body"), p.getDoubleProperty("radius"));
}

class FibreLubricationForceProxy : public SerializationProxy {
public:
    FibreLubricationForceProxy() : SerializationProxy("FibreLubricationForce") {}
    void serialize(const void* object, SerializationNode& node) const override {
        node.setIntProperty("version", 1);
        const FibreLubricationForce& force = *reinterpret_cast<const FibreLubricationForce*>(object);
        node.setIntProperty("forceGroup", force.getForceGroup());
        node.setStringProperty("name", force.getName());
        node.setDoubleProperty("viscosity", force.getViscosity());
        node.setDoubleProperty("cutoffGap", force.getCutoffGap());
        node.setDoubleProperty("contactGap", force.getContactGap());
        node.setBoolProperty("periodic", force.usesPeriodicBoundaryConditions());
        node.setBoolProperty("shifted", force.getShifted());
        node.setBoolProperty("solve", force.getSolve());
        node.setDoubleProperty("solverTolerance", force.getSolverTolerance());
        node.setIntProperty("solverMaxIterations", force.getSolverMaxIterations());
        SerializationNode& gradient = node.createChildNode("FlowGradient");
        for (int k = 0; k < 9; k++)
            gradient.setDoubleProperty("g" + std::to_string(k), force.getFlowGradient()[k]);
        serializeParticles(force, node);
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
            throw OpenMMException("Unsupported version number for FibreLubricationForce");
        FibreLubricationForce* force = new FibreLubricationForce(node.getDoubleProperty("viscosity"),
                node.getDoubleProperty("cutoffGap"), node.getDoubleProperty("contactGap"));
        force->setForceGroup(node.getIntProperty("forceGroup", 0));
        force->setName(node.getStringProperty("name", "FibreLubricationForce"));
        force->setUsesPeriodicBoundaryConditions(node.getBoolProperty("periodic", false));
        force->setShifted(node.getBoolProperty("shifted", false));
        force->setSolve(node.getBoolProperty("solve", false));
        force->setSolverTolerance(node.getDoubleProperty("solverTolerance", 1e-10));
        force->setSolverMaxIterations(node.getIntProperty("solverMaxIterations", 1000));
        std::vector<double> gradient(9);
        for (int k = 0; k < 9; k++)
            gradient[k] = node.getChildNode("FlowGradient").getDoubleProperty("g" + std::to_string(k));
        force->setFlowGradient(gradient);
        deserializeParticles(node, *force);
        return force;
    }
};

class FibreWakeForceProxy : public SerializationProxy {
public:
    FibreWakeForceProxy() : SerializationProxy("FibreWakeForce") {}
    void serialize(const void* object, SerializationNode& node) const override {
        node.setIntProperty("version", 1);
        const FibreWakeForce& force = *reinterpret_cast<const FibreWakeForce*>(object);
        node.setIntProperty("forceGroup", force.getForceGroup());
        node.setStringProperty("name", force.getName());
        node.setDoubleProperty("viscosity", force.getViscosity());
        node.setIntProperty("layers", force.getLayers());
        node.setBoolProperty("excludeSameBody", force.getExcludeSameBody());
        node.setDoubleProperty("window", force.getWindow());
        node.setBoolProperty("periodic", force.usesPeriodicBoundaryConditions());
        serializeParticles(force, node);
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
            throw OpenMMException("Unsupported version number for FibreWakeForce");
        FibreWakeForce* force = new FibreWakeForce(node.getDoubleProperty("viscosity"));
        force->setForceGroup(node.getIntProperty("forceGroup", 0));
        force->setName(node.getStringProperty("name", "FibreWakeForce"));
        force->setLayers(node.getIntProperty("layers", 1));
        force->setExcludeSameBody(node.getBoolProperty("excludeSameBody", false));
        force->setWindow(node.getDoubleProperty("window", 0.0));
        force->setUsesPeriodicBoundaryConditions(node.getBoolProperty("periodic", false));
        deserializeParticles(node, *force);
        return force;
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerFibreSerializationProxies() {
    SerializationProxy::registerProxy(typeid(FibreLubricationForce), new FibreLubricationForceProxy());
    SerializationProxy::registerProxy(typeid(FibreWakeForce), new FibreWakeForceProxy());
}

// Runs when the library is loaded (the Python package loads it before any System is serialized).
namespace {
struct RegisterAtLoad {
    RegisterAtLoad() { registerFibreSerializationProxies(); }
} registerAtLoad;
}
