#ifndef COMMON_FIBRE_UTILITIES_H_
#define COMMON_FIBRE_UTILITIES_H_

// Helpers shared by the plugin's common-compute kernels.
#include <sstream>
#include <string>

namespace FibrePlugin {

// A double as a kernel-source literal of the given type ("real", "mixed"), to 17 digits.
inline std::string sourceLiteral(double value, const char* type) {
    std::stringstream s;
    s.precision(17);
    s << "((" << type << ") " << std::scientific << value << ")";
    return s.str();
}

} // namespace FibrePlugin

#endif
