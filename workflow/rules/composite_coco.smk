rule composite_coco:
    input:
        scenes=rules.render_single.output.scenes,
        clutter_train=rules.render_clutter_train.output.scenes,
    output:
        coco=directory(str(P.coco_dir)),
    params:
        composite_coco=as_dict(CFG.composite_coco),
    log:
        str(P.logs_dir / "composite_coco.log"),
    benchmark:
        str(P.stage_benchmark("composite_coco")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/composite_coco.py"
