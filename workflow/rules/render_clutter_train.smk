rule render_clutter_train:
    input:
        models=rules.objects.output.models,
        single_scenes=rules.render_single.output.scenes,
    output:
        scenes=directory(str(P.clutter_train_scenes_dir)),
    params:
        render=as_dict(CFG.render),
        render_clutter_train=as_dict(CFG.render_clutter_train),
        val_scene_fraction=CFG.composite_coco.val_scene_fraction,
    log:
        str(P.logs_dir / "render_clutter_train.log"),
    benchmark:
        str(P.stage_benchmark("render_clutter_train")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/render_clutter_train.py"
