rule train_maskrcnn:
    input:
        coco=rules.composite_coco.output.coco,
    output:
        model=str(P.maskrcnn_model),
        curve=report(str(P.maskrcnn_loss_curve), category="2 Segmentation"),
    params:
        maskrcnn=as_dict(CFG.maskrcnn),
        train_state=str(P.maskrcnn_train_state_dir),
    threads: workflow.cores
    resources:
        gpu=1,
    log:
        str(P.logs_dir / "train_maskrcnn.log"),
    benchmark:
        str(P.stage_benchmark("train_maskrcnn")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/train_maskrcnn.py"


rule eval_maskrcnn:
    input:
        model=rules.train_maskrcnn.output.model,
        coco=rules.composite_coco.output.coco,
        clutter=rules.render_clutter.output.scenes,
    output:
        val=str(P.maskrcnn_eval("val")),
        clutter=str(P.maskrcnn_eval("clutter")),
        tables=str(P.maskrcnn_tables),
        overlays=report(str(P.maskrcnn_overlays), category="2 Segmentation"),
    params:
        maskrcnn=as_dict(CFG.maskrcnn),
        detection=as_dict(CFG.detection),
        eval_maskrcnn=as_dict(CFG.eval_maskrcnn),
    log:
        str(P.logs_dir / "eval_maskrcnn.log"),
    benchmark:
        str(P.stage_benchmark("eval_maskrcnn")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/eval_maskrcnn.py"
