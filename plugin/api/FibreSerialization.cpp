// XML serialization of FibreLubricationForce (System XML, copy.deepcopy, checkpoints of Systems).
#include "FibreLubricationForce.h"
#include "FibreWakeForce.h"
#include "FibreStokesIntegrator.h"
#include "openmm/OpenMMException.h"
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

// The integrator: its settings and state (rate, strain, shear); a Context rebuilt from it starts
// a new wake (its sources are in checkpoints, not in XML).
class FibreStokesIntegratorProxy : public SerializationProxy {
public:
    FibreStokesIntegratorProxy() : SerializationProxy("FibreStokesIntegrator") {}
    void serialize(const void* object, SerializationNode& node) const override {
        const FibreStokesIntegrator& integ = *reinterpret_cast<const FibreStokesIntegrator*>(object);
        node.setIntProperty("version", 1);
        node.setDoubleProperty("strainStep", integ.getStrainStep()).setDoubleProperty("rate", integ.getRate());
        node.setIntProperty("scheme", integ.getScheme()).setDoubleProperty("viscosity", integ.getViscosity());
        node.setDoubleProperty("strain", integ.getStrain()).setDoubleProperty("shear", integ.getShear());
        node.setIntProperty("lubricationGroup", integ.getLubricationGroup()).setIntProperty("wakeGroup", integ.getWakeGroup());
        node.setDoubleProperty("wakeSign", integ.getWakeSign()).setBoolProperty("fuse", integ.getFuseBondedForces());
        node.setIntProperty("threads", integ.getThreads()).setIntProperty("threadingThreshold", integ.getThreadingThreshold());
        node.setIntProperty("integrationForceGroups", integ.getIntegrationForceGroups());
        SerializationNode& gradient = node.createChildNode("FlowGradient");
        for (int k = 0; k < 9; k++)
            gradient.setDoubleProperty("k" + std::to_string(k), integ.getFlowGradient()[k]);
        if (integ.usesLeesEdwardsCell()) {
            std::vector<double> edges = integ.getLeesEdwardsCell();
            node.createChildNode("Cell").setDoubleProperty("lx", edges[0]).setDoubleProperty("ly", edges[1]).setDoubleProperty("lz", edges[2]);
        }
        if (integ.usesField()) {
            int nx, ny;
            double xmin, xmax, ymin, ymax, x0, x1;
            std::vector<double> ux, uy;
            integ.getField(nx, ny, xmin, xmax, ymin, ymax, ux, uy, x0, x1);
            SerializationNode& f = node.createChildNode("Field");
            f.setIntProperty("nx", nx).setIntProperty("ny", ny).setDoubleProperty("xmin", xmin).setDoubleProperty("xmax", xmax);
            f.setDoubleProperty("ymin", ymin).setDoubleProperty("ymax", ymax).setDoubleProperty("x0", x0).setDoubleProperty("x1", x1);
            SerializationNode& values = f.createChildNode("Values");
            for (size_t k = 0; k < ux.size(); k++)
                values.createChildNode("V").setDoubleProperty("x", ux[k]).setDoubleProperty("y", uy[k]);
        }
        SerializationNode& particles = node.createChildNode("Particles");
        for (int i = 0; i < integ.getNumParticles(); i++)
            particles.createChildNode("Particle").setDoubleProperty("radius", integ.getParticleRadius(i));
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
            throw OpenMMException("Unsupported version number");
        FibreStokesIntegrator* integ = new FibreStokesIntegrator(node.getDoubleProperty("strainStep"), node.getDoubleProperty("rate"),
                                                                 node.getIntProperty("scheme"), node.getDoubleProperty("viscosity"));
        integ->setStrain(node.getDoubleProperty("strain"));
        integ->setShear(node.getDoubleProperty("shear"));
        integ->setLubricationGroup(node.getIntProperty("lubricationGroup"));
        integ->setWakeGroup(node.getIntProperty("wakeGroup"), node.getDoubleProperty("wakeSign"));
        integ->setFuseBondedForces(node.getBoolProperty("fuse"));
        integ->setThreads(node.getIntProperty("threads"));
        integ->setThreadingThreshold(node.getIntProperty("threadingThreshold"));
        integ->setIntegrationForceGroups(node.getIntProperty("integrationForceGroups"));
        std::vector<double> k(9);
        for (int c = 0; c < 9; c++)
            k[c] = node.getChildNode("FlowGradient").getDoubleProperty("k" + std::to_string(c));
        integ->setFlowGradient(k);
        for (const SerializationNode& child : node.getChildren()) {
            if (child.getName() == "Cell")
                integ->setLeesEdwardsCell(child.getDoubleProperty("lx"), child.getDoubleProperty("ly"), child.getDoubleProperty("lz"));
            if (child.getName() == "Field") {
                integ->setField(child.getIntProperty("nx"), child.getIntProperty("ny"), child.getDoubleProperty("xmin"),
                                child.getDoubleProperty("xmax"), child.getDoubleProperty("ymin"), child.getDoubleProperty("ymax"),
                                child.getDoubleProperty("x0"), child.getDoubleProperty("x1"));
                int k = 0;
                for (const SerializationNode& v : child.getChildNode("Values").getChildren())
                    integ->setFieldValue(k++, v.getDoubleProperty("x"), v.getDoubleProperty("y"));
            }
        }
        for (const SerializationNode& p : node.getChildNode("Particles").getChildren())
            integ->addParticle(p.getDoubleProperty("radius"));
        return integ;
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerFibreSerializationProxies() {
    SerializationProxy::registerProxy(typeid(FibreLubricationForce), new FibreLubricationForceProxy());
    SerializationProxy::registerProxy(typeid(FibreWakeForce), new FibreWakeForceProxy());
    SerializationProxy::registerProxy(typeid(FibreStokesIntegrator), new FibreStokesIntegratorProxy());
}

// Runs when the library is loaded (the Python package loads it before any System is serialized).
namespace {
struct RegisterAtLoad {
    RegisterAtLoad() { registerFibreSerializationProxies(); }
} registerAtLoad;
}
