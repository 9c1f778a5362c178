rule objects:
    output:
        models=directory(str(P.models_dir)),
        info=str(P.models_info),
        sheet=str(P.models_sheet),
    params:
        objects=as_dict(CFG.objects),
    log:
        str(P.logs_dir / "objects.log"),
    benchmark:
        str(P.stage_benchmark("objects")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/objects.py"
