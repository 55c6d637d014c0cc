apiVersion: apps/v1
kind: Deployment
metadata:
  name: handpose
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
spec:
  replicas: 1
  strategy: {type: RollingUpdate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
    spec:
      containers:
        - name: handpose
          image: bikvil/handpose:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["python", "-m", "bikvil_handpose"]
          env:
            - {name: BIKVIL_SERVICE, value: handpose}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tcp/bikvil-router.bikvil.svc.cluster.local:7447"}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: scratch, mountPath: /data}
      volumes:
        - name: scratch
          emptyDir: {}
