"""The packages' import graphs have no cycle, lazy imports inside functions included (imports for type checking only are not imports at run time)."""

import pytest

grimp = pytest.importorskip("grimp")


@pytest.mark.parametrize("package", ["panogeo", "pap_agent"])
def test_no_import_cycle(package):
    graph = grimp.build_graph(package, cache_dir=None, exclude_type_checking_imports=True)
    cycles = []
    for importer in sorted(graph.modules):
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            if imported.startswith(importer + ".") or importer.startswith(imported + "."):
                continue  # a package and its own submodules
            back = graph.find_shortest_chain(imported, importer)
            if back:
                cycles.append(" -> ".join((importer,) + back))
    assert not cycles, "import cycles:\n" + "\n".join(cycles)
