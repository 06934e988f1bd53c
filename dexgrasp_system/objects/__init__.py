"""Object library: procedural families, fixed object sets, YCB-like analogues, mesh import, convex pieces.

An object is an ObjectSpec (family + params + seed); ``build_object(spec)`` regenerates its
ObjectModel (watertight mesh and convex collision pieces in frame M, origin at the centre of mass).
"""

from dexgrasp_system.objects.build import build_object
from dexgrasp_system.objects.families import FAMILY_NAMES
from dexgrasp_system.objects.mesh_import import import_mesh
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec
from dexgrasp_system.objects.sets import SET_NAMES, find_object, object_set

__all__ = ["FAMILY_NAMES", "SET_NAMES", "ObjectModel", "ObjectSpec", "build_object", "find_object", "import_mesh",
           "object_set"]
