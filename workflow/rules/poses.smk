rule estimate_poses:
    input:
        clutter=rules.render_clutter.output.scenes,
        single=rules.render_single.output.scenes,
        maskrcnn_model=rules.train_maskrcnn.output.model,
        slic_search=rules.optimize_slic.output.search,
        descriptor_model=rules.train_descriptors.output.model,
        template=rules.fuse_template.output.summary,
    output:
        csvs=[str(P.poses_dir / f"{c.name}.csv") for c in combinations(CFG.estimate_poses)],
        scales=[str(scales_path(P.poses_dir / f"{c.name}.csv")) for c in combinations(CFG.estimate_poses)],
        summary=str(P.poses_dir / "summary.json"),
    params:
        estimate_poses=as_dict(CFG.estimate_poses),
        registration=as_dict(CFG.registration),
        maskrcnn=as_dict(CFG.maskrcnn),
        detection=as_dict(CFG.detection),
        slic=as_dict(CFG.slic),
        descriptors=as_dict(CFG.descriptors),
    threads: workflow.cores
    log:
        str(P.logs_dir / "estimate_poses.log"),
    benchmark:
        str(P.stage_benchmark("estimate_poses")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/estimate_poses.py"


rule evaluate_poses:
    input:
        poses=rules.estimate_poses.output.summary,
        clutter=rules.render_clutter.output.scenes,
        models=rules.objects.output.models,
        models_info=rules.objects.output.info,
        single=rules.render_single.output.scenes,
        descriptor_model=rules.train_descriptors.output.model,
        template=rules.fuse_template.output.summary,
    output:
        metrics=str(P.pose_eval_dir / "pose_metrics.json"),
        tables=str(P.pose_eval_dir / "tables.md"),
        curves=report(str(P.pose_eval_dir / "error_curves.png"), category="6 Poses"),
        overlays=report(str(P.pose_eval_dir / "overlays.png"), category="6 Poses"),
    params:
        evaluate_poses=as_dict(CFG.evaluate_poses),
        estimate_poses=as_dict(CFG.estimate_poses),
        registration=as_dict(CFG.registration),
        descriptors=as_dict(CFG.descriptors),
    log:
        str(P.logs_dir / "evaluate_poses.log"),
    benchmark:
        str(P.stage_benchmark("evaluate_poses")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/evaluate_poses.py"
