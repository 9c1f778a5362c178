rule slic_crops:
    input:
        model=rules.train_maskrcnn.output.model,
        coco=rules.composite_coco.output.coco,
    output:
        crops=str(P.slic_crops),
    params:
        maskrcnn=as_dict(CFG.maskrcnn),
        detection=as_dict(CFG.detection),
        crop_size=CFG.slic.crop_size,
        max_images=CFG.slic.max_crop_images,
    log:
        str(P.logs_dir / "slic_crops.log"),
    benchmark:
        str(P.stage_benchmark("slic_crops")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/slic_crops.py"


rule optimize_slic:
    input:
        crops=rules.slic_crops.output.crops,
    output:
        search=str(P.slic_search),
        curve=report(str(P.slic_dir / "loss_curve.png"), category="3 SLIC"),
        examples=report(str(P.slic_dir / "examples.png"), category="3 SLIC"),
    params:
        slic=as_dict(CFG.slic),
    log:
        str(P.logs_dir / "optimize_slic.log"),
    benchmark:
        str(P.stage_benchmark("optimize_slic")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/optimize_slic.py"
