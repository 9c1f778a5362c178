rule objects:
    input:
        mesh_files=[str(f) for f in mesh_dir_files(CFG.objects)],
    output:
        models=directory(str(P.models_dir)),
        info=str(P.models_info),
        sheet=report(str(P.models_sheet), category="1 Data"),
    params:
        objects=as_dict(CFG.objects),
        mesh_stamps=mesh_dir_stamps(CFG.objects),
    log:
        str(P.logs_dir / "objects.log"),
    benchmark:
        str(P.stage_benchmark("objects")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/objects.py"
