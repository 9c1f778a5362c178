rule render_single:
    input:
        models=rules.objects.output.models,
    output:
        scenes=directory(str(P.single_scenes_dir)),
        sheet=report(str(P.single_sheet), category="1 Data"),
    params:
        render=as_dict(CFG.render),
        render_single=as_dict(CFG.render_single),
    log:
        str(P.logs_dir / "render_single.log"),
    benchmark:
        str(P.stage_benchmark("render_single")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/render_single.py"
