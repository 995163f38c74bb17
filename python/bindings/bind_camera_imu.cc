#include "python/bindings/bindings.h"

namespace eurocalib::python {

void BindCameraImu(pybind11::module_& m) { (void)m; }

}  // namespace eurocalib::python
