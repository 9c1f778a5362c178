rule render_clutter:
    input:
        models=rules.objects.output.models,
    output:
        scenes=directory(str(P.clutter_scenes_dir)),
        sheet=report(str(P.clutter_sheet), category="1 Data"),
    params:
        render=as_dict(CFG.render),
        render_clutter=as_dict(CFG.render_clutter),
    log:
        str(P.logs_dir / "render_clutter.log"),
    benchmark:
        str(P.stage_benchmark("render_clutter")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/render_clutter.py"
