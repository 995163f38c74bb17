#include "python/bindings/bindings.h"

namespace eurocalib::python {

void BindGroundTruth(pybind11::module_& m) { (void)m; }

}  // namespace eurocalib::python
