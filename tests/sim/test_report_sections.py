"""Which sections a report prints: those that add to its main table."""

from sim.pipelines.report import ABLATIONS, ablation_sections


def test_a_run_with_one_ablations_variants_prints_no_ablation_section():
    # make run's methods: the field table would repeat two rows of the main table
    assert ablation_sections(("stepnav", "stepnav-depthsafe", "flownav")) == {}
    assert ablation_sections(("stepnav", "flownav", "vint", "nomad", "navibridger", "expert",
                              "stepnav-depthsafe")) == {}


def test_an_ablation_run_prints_each_table_it_holds_in_the_papers_order():
    methods = ("stepnav", "stepnav-gaussian", "stepnav-nodifp", "stepnav-ddim", "flownav")
    tables = ablation_sections(methods)
    assert tables == {"prior": ["stepnav", "stepnav-gaussian"],
                      "features": ["stepnav", "stepnav-nodifp"],
                      "refinement": ["stepnav", "stepnav-ddim"]}
    every = tuple(m for members in ABLATIONS.values() for m in members)
    assert list(ablation_sections(every)) == list(ABLATIONS)
