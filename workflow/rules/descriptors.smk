rule train_descriptors:
    input:
        scenes=rules.render_single.output.scenes,
        clutter_scenes=[rules.render_clutter_train.output.scenes] if CFG.descriptors.pair_mix.clutter else [],
    output:
        model=str(P.descriptors_model),
        curve=report(str(P.descriptors_loss_curve), category="4 Descriptors"),
    params:
        descriptors=as_dict(CFG.descriptors),
        train_state=str(P.descriptors_train_state_dir),
    threads: workflow.cores
    resources:
        gpu=1,
    log:
        str(P.logs_dir / "train_descriptors.log"),
    benchmark:
        str(P.stage_benchmark("train_descriptors")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/train_descriptors.py"


rule eval_descriptors:
    input:
        model=rules.train_descriptors.output.model,
        scenes=rules.render_single.output.scenes,
        baseline=[CFG.eval_descriptors.baseline_model] if CFG.eval_descriptors.baseline_model else [],
    output:
        summary=str(P.descriptors_eval),
        cdf=report(str(P.descriptors_dir / "eval_cdf.png"), category="4 Descriptors"),
        images=report(str(P.descriptors_dir / "descriptor_images.png"), category="4 Descriptors"),
    params:
        descriptors=as_dict(CFG.descriptors),
        eval_descriptors=as_dict(CFG.eval_descriptors),
    log:
        str(P.logs_dir / "eval_descriptors.log"),
    benchmark:
        str(P.stage_benchmark("eval_descriptors")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/eval_descriptors.py"
